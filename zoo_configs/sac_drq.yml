# DrQ-style pixel SAC (Kostrikov et al. 2020; DrQ-v2's K = M = 1): the shared-CNN SAC baseline
# (sb3_aerr/sac/baseline.py, critic-trained CNN, detached for the actor) on 3 stacked frames,
# every sampled image shifted by up to 4 px each way with its border repeated (sb3_aerr/common/augment.py).
#   python -m sb3_aerr.train --algo sac_shared --env RoombaDock-v0 -conf zoo_configs/sac_drq.yml
# SAC numbers as in zoo_configs/aerr_sac.yml (same origins); CPU scale: zoo_configs/sac_drq_cpu.yml.
RoombaDock-v0:
  frame_stack: 3               # [DrQ] 3 frames
  n_timesteps: 500000
  policy: sb3_aerr.sac.baseline.SharedCnnSACPolicy
  buffer_size: 250000          # [choice] obs and next_obs, 3 frames each: ~10 GB at 84 px
  learning_starts: 10000
  batch_size: 256
  learning_rate: !!float 3e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  replay_buffer_class: sb3_aerr.common.augment.RandomShiftReplayBuffer
  replay_buffer_kwargs: "dict(pad=4)"  # [DrQ] +-4 px at 84 px
  policy_kwargs: "dict(features_extractor_kwargs=dict(features_dim=512), net_arch=[256, 256])"
