"""Reinforcement learning: Independent PPO over the driving ParallelEnv."""
