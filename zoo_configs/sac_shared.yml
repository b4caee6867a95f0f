# The AERR paper's baseline (figure 6): SAC with one CNN shared by actor and critic, trained by
# the critic and detached for the actor (SAC-AE / DrQ convention; see sb3_aerr/sac/baseline.py).
#   python -m sb3_aerr.train --algo sac_shared --env RoombaDock-v0 -conf zoo_configs/sac_shared.yml
# algo `sac_shared` is stock SB3 SAC under its own name (its own log folder). SAC numbers as in
# zoo_configs/aerr_sac.yml (same origins); CPU scale: zoo_configs/sac_shared_cpu.yml.
RoombaDock-v0:
  n_timesteps: 500000
  policy: sb3_aerr.sac.baseline.SharedCnnSACPolicy
  buffer_size: 250000          # [choice] SB3 stores obs and next_obs: ~3.5 GB
  learning_starts: 10000
  batch_size: 256
  learning_rate: !!float 3e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(features_extractor_kwargs=dict(features_dim=512), net_arch=[256, 256])"
