"""What a phone does to the sound of a pour: gain, distance, background, room, codec, clipping.

The simulator's audio is a clean studio signal; a user's recording is not. `AudioRealism` turns one
whole recording (an episode's consecutive windows) into what a phone on the counter would have
captured, in this order, as the sound travels:

1. room: the source convolved with a synthesized impulse response (exponentially decaying noise
   whose decay gives `reverb_rt60_s`, slightly darker as it decays), mixed at the
   direct-to-reverberant ratio that `mic_distance_m` gives (the direct sound falls as 1/r, the
   diffuse field does not);
2. background, added at the microphone: mains hum (fundamental + harmonics) at `hum_db` below the
   pour, pink noise at `noise_snr_db` below it, and `bursts_per_s` short broadband clatters;
3. gain: `gain_db` (a phone's level is arbitrary); then clipping: the waveform's top `clip_drive_db`
   is cut flat, as an overloaded input or a hard limiter does, at the recording's peak level
   (0: no clipping);
4. codec: an AAC round trip through pyav at `aac_bitrate` (the encoder's priming delay is removed,
   so windows stay aligned with the frames).

Levels "below the pour" are relative to the pour's loud level at the microphone (its 95th-percentile
window RMS after the room), so a preset means the same on a quiet and a loud recording and at any
distance. Randomness comes from the
generator passed in; the same seed gives the same recording.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import scipy.signal

from ucmr_policy.constants import window_samples


@dataclass(frozen=True)
class AudioRealism:
    """One recording chain; None or 0 switches a stage off (the defaults are all off: identity)."""

    gain_db: float = 0.0
    mic_distance_m: float | None = None  # None: close-miked, no room
    reverb_rt60_s: float = 0.0
    hum_db: float | None = None  # hum level below the pour's loud level (dB, positive = quieter)
    hum_hz: float = 50.0
    noise_snr_db: float | None = None  # pink background this far below the pour's loud level
    bursts_per_s: float = 0.0  # intermittent clatter (20 ms broadband bursts) ...
    burst_snr_db: float = 6.0  # ... this far below the pour's loud level
    clip_drive_db: float = 0.0
    aac_bitrate: int | None = None  # bits/s, e.g. 96_000 .. 256_000 for phones

    def __post_init__(self) -> None:
        problems = []
        if self.mic_distance_m is not None and not self.mic_distance_m > 0:
            problems.append(f"mic_distance_m must be positive, got {self.mic_distance_m}")
        if self.reverb_rt60_s < 0 or (self.reverb_rt60_s > 0) != (self.mic_distance_m is not None):
            problems.append("reverb_rt60_s > 0 and mic_distance_m go together (a room needs a distance)")
        if self.bursts_per_s < 0 or self.clip_drive_db < 0:
            problems.append("bursts_per_s and clip_drive_db must be >= 0")
        if self.aac_bitrate is not None and not 16_000 <= self.aac_bitrate <= 512_000:
            problems.append(f"aac_bitrate must be in [16000, 512000] bits/s, got {self.aac_bitrate}")
        if problems:
            raise ValueError("bad AudioRealism: " + "; ".join(problems))

    @property
    def is_identity(self) -> bool:
        return self == AudioRealism()

    def apply(self, recording: np.ndarray, sample_rate: int, rng: np.random.Generator) -> np.ndarray:
        """A 1-D float recording -> the same length as the phone would have captured it (float32)."""
        x = np.asarray(recording, dtype=np.float64).reshape(-1)
        if self.is_identity or len(x) == 0:
            return x.astype(np.float32)
        if self.mic_distance_m is not None:
            x = _room(x, sample_rate, self.reverb_rt60_s, self.mic_distance_m, rng)
        loud = _loud_rms(x, sample_rate)  # the pour as it arrives at the microphone
        t = np.arange(len(x)) / sample_rate
        if self.hum_db is not None:
            hum = sum(np.sin(2 * np.pi * self.hum_hz * k * t + rng.uniform(0, 2 * np.pi)) / k for k in (1, 2, 3, 4, 5))
            x = x + loud * 10 ** (-self.hum_db / 20) * hum / np.std(hum)
        if self.noise_snr_db is not None:
            x = x + loud * 10 ** (-self.noise_snr_db / 20) * pink_noise(rng, len(x))
        if self.bursts_per_s > 0:
            x = x + loud * 10 ** (-self.burst_snr_db / 20) * _bursts(rng, len(x), sample_rate, self.bursts_per_s)
        x = x * 10 ** (self.gain_db / 20)
        if self.clip_drive_db > 0:
            ceiling = np.max(np.abs(x)) * 10 ** (-self.clip_drive_db / 20)
            x = np.clip(x, -ceiling, ceiling) / max(ceiling, 1e-12) * min(1.0, np.max(np.abs(x)))
        if self.aac_bitrate is not None:
            x = aac_round_trip(x, sample_rate, self.aac_bitrate)
        return x.astype(np.float32)

    def apply_windows(self, windows: np.ndarray, sample_rate: int, rng: np.random.Generator) -> np.ndarray:
        """(T, n) consecutive windows of one recording -> (T, n), through `apply`."""
        windows = np.asarray(windows)
        return self.apply(windows.reshape(-1), sample_rate, rng).reshape(windows.shape)


# Levels from what phone recordings of pours measured (loudest vs quietest 10 % of windows 23-76 dB
# apart): the background sits 25-40 dB under the pour; "phone" combines every stage. "kitchen" is the
# annotated real phone clip's conditions (tests/data/real_pours/: a quiet kitchen, no background noise noted,
# AAC at 96 kbit/s): the phone a hand's breadth from the container, a short, furnished-kitchen decay,
# mild background, no clatter, no clipping. The "room" and "phone" rooms (1-1.5 m, RT60 0.4-0.6 s) smear
# the transients more than that clip shows (`ucmr-audio-realism`).
REALISM_PRESETS: dict[str, AudioRealism] = {
    "clean": AudioRealism(),
    "gain": AudioRealism(gain_db=-30.0),
    "noise": AudioRealism(hum_db=35.0, noise_snr_db=25.0, bursts_per_s=0.5, burst_snr_db=10.0),
    "room": AudioRealism(mic_distance_m=1.5, reverb_rt60_s=0.6),
    "codec": AudioRealism(aac_bitrate=96_000),
    "clipping": AudioRealism(clip_drive_db=6.0),
    "phone": AudioRealism(
        gain_db=-20.0,
        mic_distance_m=1.0,
        reverb_rt60_s=0.4,
        hum_db=40.0,
        noise_snr_db=30.0,
        bursts_per_s=0.3,
        burst_snr_db=10.0,
        clip_drive_db=3.0,
        aac_bitrate=128_000,
    ),
    "kitchen": AudioRealism(
        gain_db=-20.0,
        mic_distance_m=0.3,
        reverb_rt60_s=0.2,
        hum_db=50.0,
        noise_snr_db=40.0,
        aac_bitrate=96_000,
    ),
}
NUISANCES = ("gain", "noise", "room", "codec", "clipping")  # one stage each; "phone" combines them


def realism_preset(name: str) -> AudioRealism:
    if name not in REALISM_PRESETS:
        raise ValueError(f"audio realism preset must be one of {sorted(REALISM_PRESETS)}, got {name!r}")
    return REALISM_PRESETS[name]


def _loud_rms(x: np.ndarray, sample_rate: int) -> float:
    n = window_samples(sample_rate)
    usable = len(x) // n * n
    if usable == 0:
        return float(np.sqrt(np.mean(x * x)) + 1e-12)
    rms = np.sqrt(np.mean(x[:usable].reshape(-1, n) ** 2, axis=1))
    return float(np.percentile(rms, 95) + 1e-12)


def pink_noise(rng: np.random.Generator, n: int) -> np.ndarray:
    """n samples of unit-RMS pink noise (power falling 3 dB per octave), no DC."""
    spectrum = np.fft.rfft(rng.standard_normal(n))
    spectrum[1:] /= np.sqrt(np.arange(1, len(spectrum)))
    spectrum[0] = 0.0
    y = np.fft.irfft(spectrum, n)
    return y / (np.std(y) + 1e-12)


def _bursts(rng: np.random.Generator, n: int, sample_rate: int, rate: float) -> np.ndarray:
    """Poisson-timed 20 ms noise bursts with a fast attack and exponential decay, unit RMS while on."""
    out = np.zeros(n)
    length = int(0.02 * sample_rate)
    envelope = np.exp(-np.arange(length) / (0.005 * sample_rate))
    for start in np.flatnonzero(rng.random(n // length) < rate * length / sample_rate) * length:
        span = min(length, n - start)
        out[start : start + span] += rng.standard_normal(span) * envelope[:span] * 2.0
    return out


def impulse_response(sample_rate: int, rt60_s: float, rng: np.random.Generator) -> np.ndarray:
    """A synthetic diffuse tail: noise decaying 60 dB in rt60_s, low-passed more as it decays, unit energy."""
    n = max(int(rt60_s * sample_rate), 1)
    t = np.arange(n) / sample_rate
    tail = rng.standard_normal(n) * 10 ** (-3 * t / max(rt60_s, 1e-6))
    sos = scipy.signal.butter(1, 4000.0, "lowpass", fs=sample_rate, output="sos")
    darker = scipy.signal.sosfilt(sos, tail)
    mix = np.clip(t / max(rt60_s, 1e-6), 0, 1)
    ir = (1 - mix) * tail + mix * darker
    return ir / np.sqrt(np.sum(ir * ir) + 1e-12)


REFERENCE_DISTANCE_M = 0.1  # the simulator's sound is as heard from here (the stream's splash zone)
CRITICAL_DISTANCE_M = 0.5  # where the diffuse field is as loud as the direct sound (a small kitchen)


def _room(x: np.ndarray, sample_rate: int, rt60_s: float, distance_m: float, rng) -> np.ndarray:
    """Direct sound falling as 1/r from REFERENCE_DISTANCE_M, plus a diffuse field that does not."""
    direct = x * min(1.0, REFERENCE_DISTANCE_M / distance_m)
    if rt60_s <= 0:
        return direct
    wet = scipy.signal.fftconvolve(x, impulse_response(sample_rate, rt60_s, rng))[: len(x)]
    return direct + wet * REFERENCE_DISTANCE_M / CRITICAL_DISTANCE_M


AAC_PRIMING_SAMPLES = 1024  # FFmpeg's AAC encoder delay: the decoded stream starts this much late


def aac_round_trip(x: np.ndarray, sample_rate: int, bitrate: int) -> np.ndarray:
    """Encode to AAC in an in-memory ADTS stream with pyav, decode, and realign to the input."""
    import av

    source = np.clip(np.asarray(x, dtype=np.float32).reshape(-1), -1.0, 1.0)
    buffer = io.BytesIO()
    with av.open(buffer, mode="w", format="adts") as container:
        stream = container.add_stream("aac", rate=sample_rate, layout="mono")
        stream.bit_rate = int(bitrate)
        frame_size = 1024
        for start in range(0, len(source), frame_size):
            chunk = source[start : start + frame_size]
            frame = av.AudioFrame.from_ndarray(chunk[None, :], format="flt", layout="mono")
            frame.sample_rate = sample_rate
            frame.pts = start
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)
    buffer.seek(0)
    decoded = []
    with av.open(buffer, mode="r", format="adts") as container:
        for frame in container.decode(audio=0):
            decoded.append(frame.to_ndarray().astype(np.float64).mean(axis=0))
    y = np.concatenate(decoded) if decoded else np.zeros(0)
    y = y[AAC_PRIMING_SAMPLES : AAC_PRIMING_SAMPLES + len(source)]
    return np.pad(y, (0, len(source) - len(y)))
