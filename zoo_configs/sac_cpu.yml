# Stock SB3 SAC("CnnPolicy") with 4 stacked frames, CPU scale. The SAC numbers, image and
# head sizes of zoo_configs/aerr_sac_cpu.yml (see its [measured] costs), so curves compare at equal
# steps, except two settings that file measured for AERR: one env with train_freq 2 here (the same
# updates per env step as its 2 envs with train_freq 1) and one-step TD targets (its n_steps 3).
#   python -m sb3_aerr.train --algo sac --env RoombaDock-v0 -conf zoo_configs/sac_cpu.yml
RoombaDock-v0:
  env_kwargs:
    image_size: 36
  frame_stack: 4               # [choice] as zoo_configs/sac.yml
  n_timesteps: 100000
  policy: CnnPolicy
  buffer_size: 100000          # obs and next_obs, 4 frames each: ~1 GB at 36 px
  learning_starts: 1000
  batch_size: 32
  learning_rate: !!float 3e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 2
  gradient_steps: 1
  ent_coef: auto_0.1
  policy_kwargs: "dict(features_extractor_kwargs=dict(features_dim=128), net_arch=[128, 128])"
