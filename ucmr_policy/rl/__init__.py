"""Algorithm pieces shared by the policies: whole-episode rollouts, PPO, Self-BC, checkpoints, evaluation."""
