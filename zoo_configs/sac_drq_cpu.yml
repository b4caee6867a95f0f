# DrQ-style pixel SAC (see zoo_configs/sac_drq.yml), CPU scale. The SAC numbers, image and
# head sizes of zoo_configs/aerr_sac_cpu.yml (see its [measured] costs), so curves compare at equal
# steps, except two settings that file measured for AERR: one env with train_freq 2 here (the same
# updates per env step as its 2 envs with train_freq 1) and one-step TD targets (its n_steps 3).
#   python -m sb3_aerr.train --algo sac_shared --env RoombaDock-v0 -conf zoo_configs/sac_drq_cpu.yml
RoombaDock-v0:
  env_kwargs:
    image_size: 36
  frame_stack: 3               # [DrQ] 3 frames
  n_timesteps: 100000
  policy: sb3_aerr.sac.baseline.SharedCnnSACPolicy
  buffer_size: 100000          # obs and next_obs, 3 frames each: ~0.8 GB at 36 px
  learning_starts: 1000
  batch_size: 32
  learning_rate: !!float 3e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 2
  gradient_steps: 1
  ent_coef: auto_0.1
  replay_buffer_class: sb3_aerr.common.augment.RandomShiftReplayBuffer
  replay_buffer_kwargs: "dict(pad=2)"  # [choice] DrQ's 4 px at 84 px, scaled to 36 px (4 * 36 / 84 = 1.7)
  policy_kwargs: "dict(features_extractor_kwargs=dict(features_dim=128), net_arch=[128, 128])"
