# Stock SB3 SAC baselines (the AERR paper, figure 6, second baseline: SAC("CnnPolicy") with
# frame stacking, docs/design.md section 1) and the privileged-state reference.
#   python -m sb3_aerr.train --algo sac --env RoombaDock-v0 -conf zoo_configs/sac.yml
# SAC numbers are those of zoo_configs/aerr_sac.yml (same origins); CPU scale: sac_cpu.yml.
RoombaDock-v0:
  frame_stack: 4               # [choice] DQN's (Mnih et al. 2015) and rl_zoo3's Atari stack
  n_timesteps: 500000
  policy: CnnPolicy            # [SB3] NatureCNN trunk; actor and critic each have their own
  buffer_size: 100000          # [choice] SB3 stores obs and next_obs, 4 frames each: ~5.6 GB
  learning_starts: 10000
  batch_size: 256
  learning_rate: !!float 3e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(features_extractor_kwargs=dict(features_dim=512), net_arch=[256, 256])"

# The privileged state vector: the reference curve for the pixel agents (docs/design.md section 4:
# the task was tuned until SAC here docks in >= 80% of episodes within 30k steps).
RoombaDockState-v0:
  n_timesteps: 30000           # [DESIGN] section 4
  policy: MlpPolicy
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256              # [SB3]
  learning_rate: !!float 3e-4  # [SB3]
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[256, 256])"  # [SB3]
