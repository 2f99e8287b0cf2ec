"""The learning layers: Sailing (PPO, COMA), Control, training and evaluation."""

NUM_ENVS = 8  # episodes a rollout worker sails at once (PPOConfig.num_envs' default)
