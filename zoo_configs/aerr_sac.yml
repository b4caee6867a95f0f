# AERR-SAC, paper scale (the AERR paper, section 5: "Both the baseline approach and the AERR
# approach used variants of the soft actor-critic"). Runs unchanged on a GPU (--device cuda).
#   python -m sb3_aerr.train --algo aerr_sac --env RoombaDock-v0 -conf zoo_configs/aerr_sac.yml
# The CPU-scale configuration is zoo_configs/aerr_sac_cpu.yml (rl_zoo3 keys configs by env id,
# so each scale has its own file; the two baselines follow the same split).
# Origins: [paper] the AERR paper; [SB3] Stable-Baselines3 2.9.2 SAC defaults (those of the SAC
# paper, Haarnoja et al. 2018); [DESIGN] docs/design.md; [choice] not in the paper, set
# here and shared with the baselines in zoo_configs/sac.yml and zoo_configs/sac_shared.yml.
RoombaDock-v0:                 # [paper] 84x84 grayscale front camera (envs/: 10 Hz, 50 s episodes)
  n_timesteps: 500000          # [choice] the paper's figure 6 does not state its step count
  policy: AERRPolicy
  buffer_size: 500000          # [choice] every step of the run; AERR stores each image once (~4.6 GB at 9166 B a step)
  learning_starts: 10000       # [choice] 20 episodes of random actions (the encoder runs, DESIGN 1)
  batch_size: 256              # [SB3]
  learning_rate: !!float 3e-4  # [SB3] SAC's actor, critic and entropy coefficient
  gamma: 0.99                  # [SB3] (the env's reward shaping keeps its own gamma=1, envs/roomba_dock.py)
  tau: 0.005                   # [SB3]
  train_freq: 1                # [SB3] one update per environment step
  gradient_steps: 1            # [SB3]
  callback:                    # [choice] recall and imagination strips in tensorboard as training goes
    - sb3_aerr.memory.callbacks.MemoryLogCallback:
        every_n_steps: 10000
        n_episodes: 2
        controller: scripted   # episodes that find the dock, also before the agent can
  policy_kwargs: "dict(
    latent_dim=512,
    lags=(1, 2, 4, 8, 16, 32),
    priors=('unconditional', 'forward', 'associative'),
    beta=0.01,
    forward_uses_action=True,
    critic_trains_encoder=False,
    features_extractor_kwargs=dict(features_dim=512),
    net_arch=[256, 256],
  )"
  # latent_dim=512 [paper: "two vectors of length 512", mean and log std]; lags [paper: Z_{t-1},
  # Z_{t-2}, Z_{t-4}, ..., Z_{t-32}]; priors: all three, the paper's "combined" system [paper];
  # beta=0.01 [choice: AERRPolicy's default, the paper gives none]; forward_uses_action [DESIGN 1];
  # The image trunk's layers and the objective are AERRPolicy's image defaults (from 2026-12-15:
  # stride-2 layers, from 2026-12-23 a 4x4 stride-4 patch layer and two stride-2 layers, a calibrated
  # image variance, past-frame recall targets, latent bound 3; not the paper's, which recalled far
  # worse, docs/results/recall). The paper's objective and trunk:
  #   conv_layers=[[8, 4], [4, 2], [3, 1], [3, 1]], likelihood='unit', obs_lags=(), latent_bound=None.
  # obs_balance is left at 0, the plain reconstruction; the CPU-scale config uses 1.0, without
  # which the 36 px latent left out the dock (zoo_configs/aerr_sac_cpu.yml; untried at 84 px).
  # critic_trains_encoder=False: the representation is task-independent [paper, DESIGN 1];
  # features_dim=512: the trunk's "4 convolution layers with ReLU ... and a fully connected
  # layer" [paper] is AERRCnnExtractor (its layers are not the paper's: see above); net_arch [SB3]. The posterior, decoder and prior MLPs are
  # AERRPolicy's image defaults: one hidden layer of 512 in the posterior and the priors [choice; 256 is
  # cheaper but reconstructed worse, docs/bench.md], none in the decoder torso [measured: since
  # 2026-12-21, docs/results/recall sections 8 and 9; before, 512].
