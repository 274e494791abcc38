# PPO: no curriculum; N copies of every level from the start.
name: ppo
schedule: none
