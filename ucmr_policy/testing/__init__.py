"""Stand-in data for tests and smoke runs. No production path imports this package.

`synthetic_encoder_data`: a seeded 2-D cartoon of the pouring scene as an `EncoderTrainingSet`.
`pour_audio`: pouring recordings from first principles (not our synthesizer), for the labeler.
"""
