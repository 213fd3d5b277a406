"""Learning: policies (M2oE and the baselines), PPO, rollout storage, the observation normalizer,
checkpoints, multi-GPU helpers and the runner that owns the training loop."""
