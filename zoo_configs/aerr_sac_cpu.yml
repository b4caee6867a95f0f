# AERR-SAC, CPU scale: what learns at all on a 2-core machine without a GPU.
#   python -m sb3_aerr.train --algo aerr_sac --env RoombaDock-v0 -conf zoo_configs/aerr_sac_cpu.yml
# Same task as the paper-scale zoo_configs/aerr_sac.yml, cheaper everywhere. The baselines at
# this scale (zoo_configs/sac_cpu.yml, sac_shared_cpu.yml, sac_drq_cpu.yml) share the image size, the
# head sizes, the batch, buffer, learning rate, gamma, tau and updates per env step, so that curves
# compare at equal steps and equal data. They differ from this file in two settings measured for AERR
# (see below): they collect with one env and train_freq 2 (the same updates per env step as n_envs 2,
# train_freq 1 here) and use one-step TD targets (n_steps 3 here).
# [measured] one environment step plus one update, 1 thread, this machine (2 shared cores):
#   48 px, batch 64:  AERR 71 ms, shared-CNN SAC 56 ms, frame-stack SAC 106 ms (paper-ish nets);
#   36 px, batch 32:  AERR 40 ms, shared-CNN SAC 31 ms, frame-stack SAC 45 ms (the nets below).
# Origins: [paper], [SB3], [DESIGN], [measured], [choice] as in zoo_configs/aerr_sac.yml.
RoombaDock-v0:
  env_kwargs:
    image_size: 36             # [measured] the smallest the CNNs accept (SB3: at least 36 px a side)
  n_timesteps: 100000          # [choice] what fits a 2-hour sitting on 2 cores (two runs in parallel)
  policy: AERRPolicy
  buffer_size: 100000          # [choice] every step of the run
  learning_starts: 1000        # [choice] 2 episodes of random actions
  batch_size: 32               # [measured] cost grows ~linearly with the batch on CPU
  learning_rate: !!float 3e-4  # [SB3]
  gamma: 0.99                  # [SB3] and the env's reward shaping
  tau: 0.005                   # [SB3]
  n_envs: 2                    # [measured] two rooms collected side by side (docs/results/curves_cpu, 2026-12-22)
  train_freq: 1                # [measured] one update a vector step, i.e. every 2 env steps: halves the cost
                               # [measured] with one env and train_freq 2 (this file until 2026-12-22): see n_envs below
                               # [measured] early_train_freq=1, early_steps=25000 (one update a step
                               # until 25k): 127/150 final rooms on 3 seeds vs 130/150, 1.26x the time,
                               # still a late seed (docs/results/curves_cpu, 2026-12-21): not used
  gradient_steps: 1
  n_steps: 3                   # [measured] 3-step TD targets (SB3's n_steps; DrQ-v2 uses 3); see below
  ent_coef: auto_0.1           # [SAC-AE, DrQ] initial temperature 0.1 (SB3: 1.0); see below
  callback:                    # [choice] recall and imagination strips in tensorboard as training goes
    - sb3_aerr.memory.callbacks.MemoryLogCallback:
        every_n_steps: 2500
        n_episodes: 2
        controller: scripted   # episodes that find the dock, also before the agent can
  policy_kwargs: "dict(
    latent_dim=64,
    lags=(1, 2, 4, 8, 16, 32),
    priors=('unconditional', 'forward', 'associative'),
    beta=0.01,
    forward_uses_action=True,
    critic_trains_encoder=True,
    critic_encoder_weight=1000.0,
    encoder_net_arch=(128,),
    decoder_net_arch=(128,),
    prior_net_arch=(128,),
    image_channels=(16, 32, 32, 32),
    features_extractor_kwargs=dict(features_dim=128),
    net_arch=[128, 128],
    latent_bound=3.0,
    aerr_learning_rate=1e-3,
    obs_balance=1.0,
    image_shift=2,
    refresh_sweep_every=1000,
    target_encoder_tau=0.05,
    recall_chain='none',
    conv_layers=((4, 2, 1), (4, 2, 1), (4, 2, 1), (4, 2, 1)),
  )"
  # lags and priors as the paper [paper]; latent 64 (paper 512), MLPs of 128 (AERRPolicy's image
  # defaults: 512; the decoder torso none), decoder filters halved, trunk features 128 (paper-scale 512): [measured] cost above.
  # ent_coef: [measured] with SB3's initial temperature 1.0 and train_freq 2 the temperature was
  # still 0.12 after 15k steps (its log falls by about lr per update), so the entropy bonus outweighed
  # the shaped reward for most of a CPU run; no pixel method docked by 27.5k steps. SAC-AE and
  # DrQ start at 0.1. State-variant check (stock SAC, batch 32, train_freq 2, nets 128, 10 eval
  # episodes): 1.0 start 0.0/0.5/0.4/0.2/0.1/0.1 at 5k..30k; 0.1 start 0.0/0.4/0.2/0.2/0.4/1.0.
  # latent_bound and aerr_learning_rate: [measured] 3000 AERR updates of a fresh model on a fixed
  # 20k-step RoombaDock buffer (its stored latents from another encoder): unbounded, the context
  # latents grew update after update (recon_lags 80 -> 2092, recon_obs 17 -> 16); with the posterior
  # mean bounded by 3 tanh(m / 3), recon_lags 62 -> 50 and recon_obs 17 -> 7.8; with lr 1e-3 as
  # well (SAC-AE's encoder/decoder rate), recon_lags 51 -> 19 and recon_obs 13.5 -> 6.0. Unbounded
  # at lr 1e-3 it overflowed. A live unbounded run showed the same growth early (latent norm 26 and
  # recon_lags 130 at 5k steps) before settling.
  # obs_balance: [measured] not in the paper (docs/results/curves_cpu). With the plain squared error
  # (obs_balance=0, this file until 2026-12-13) the latent left out the dock, about 1% of a 36 px frame
  # and its only black pixels: decoded frames showed no dock, and AERR-SAC docked in 0 of 60 final-
  # evaluation rooms after 140-200k steps (shared-CNN baseline 6 of 60). On a fixed 100k-step buffer,
  # 6000 updates of a fresh model: mean error on the black pixels 0.31 plain, 0.24 at 0.5, 0.20 at 1.0
  # (all pixels 0.042, 0.050, 0.081). Live, obs_balance=1.0 docked from 15-20k steps on both seeds.
  # image_shift: [measured] not in the paper (docs/results/curves_cpu, 2026-12-17): DrQ's random shift
  # inside AERR, the trunk reading O_t and O_{t+1} shifted by up to 2 px (DrQ's 4 px at 84 px), the
  # decoder reconstructing the unshifted frame. Two seeds, mean evaluation success over 50-100k 0.30 and
  # 0.38 against 0.08 without it (one seed, the same settings otherwise); final evaluations at 100k
  # (50 rooms) 0/50 and 15/50 against 7/50: it learns, and then it is unstable.
  # critic_trains_encoder and critic_encoder_weight: [measured] not in the paper (docs/results/curves_cpu,
  # 2026-12-17). Under the calibrated likelihood the reconstruction's gradient on the encoder is about
  # 1000x the critic's (trunk 1.3e3 vs 1.4), so critic_trains_encoder alone hardly changed anything;
  # scaled by 1000, with image_shift=2, seeds 0, 1, 2 docked 41/50, 19/50, 13/50 final rooms at 100k
  # (0.49 over the three) against 0/50 and 15/50 for image_shift alone and 28/50 and 19/50 for
  # DrQ-style SAC (0.47): level with DrQ, the best AERR setting measured. The paper's
  # task-independent representation is critic_trains_encoder=False.
  # refresh_sweep_every: [measured] not in the paper (docs/results/curves_cpu, 2026-12-17): every 1000
  # updates every stored step is re-encoded in order of episode step (no gradient), so that updates
  # read contexts as acting computes them. Seeds 0, 1, 2 docked 25/50, 34/50, 26/50 final rooms at
  # 100k against 41/50, 19/50, 13/50 without it (same rooms; 85/150 against 73/150; mean evaluation
  # success over 50-100k 0.49 against 0.41), and their frozen policies dock as often as learning ones
  # (without it, 0.31 against 0.72 of a room sequence). A sweep of a full 100k buffer costs ~13.5 s on one thread.
  # n_steps: [measured] not in the paper (docs/results/curves_cpu, 2026-12-17): the TD target sums 3
  # rewards and bootstraps from the latent 3 steps on (the AERR buffer forms the window, stopping at an
  # episode end). With everything else as above, seeds 0, 1 and 2 docked 49/50, 48/50 and 27/50 final
  # rooms at 100k (124/150) against 25/50, 34/50 and 26/50 (85/150) with one-step targets; mean
  # evaluation success over 50-100k 0.73, 0.81 and 0.33 against 0.39, 0.60 and 0.49. Seeds 3 and 4, run
  # afterwards: 48/50 and 34/50 (206/250 over five seeds). DrQ-style SAC with them (sac_drq with
  # RandomShiftNStepReplayBuffer), five seeds: 43, 0, 21, 47 and 13 of 50 (28/50 and 19/50 without);
  # zoo_configs/sac_drq_cpu.yml keeps its one-step targets.
  # target_encoder_tau: [measured] not in the paper (docs/results/curves_cpu, 2026-12-21): the TD target
  # reads a Polyak-averaged copy of the trunk and posterior (SAC-AE's 0.05), since with the critic's
  # gradient in the encoder, the encoder that the target critic reads otherwise moves every critic step.
  # Five seeds, everything else as above, the same 50 final rooms: 46, 38, 46, 45, 37 of 50 (212/250)
  # against 49, 48, 27, 48, 34 (206/250); mean evaluation success over 50-100k 0.75 against 0.66; the
  # five seeds' mean evaluation first >= 0.8 at 80k against 95k; mean time to dock where docked 14.4 s
  # against 15.6 s. The worst seed 37 against 27 of 50, the best 46 against 49.
  # n_envs and train_freq: [measured] (docs/results/curves_cpu, 2026-12-22): two envs collecting, one update a
  # vector step (the same updates, batch and env steps as one env with train_freq 2). Seeds 0, 1, 2, the same
  # 50 final rooms at 100k: 48, 46, 49 of 50 (143/150), every seed past 80%, time to dock 14.2, 14.1, 13.1 s,
  # against 46, 38, 46 (130/150) with one env; mean evaluation success over 50-100k 0.85 against 0.81; the mean
  # curve at 0.8 from 45k against 80k. The rule set before the runs (>= 130/150 and >= 0.81) was met. The
  # baselines' CPU configs collect with one env.
  # posterior_norm='layer': [measured] not used here yet (docs/results/curves_cpu, 2026-12-22). With
  # latent_bound=3 alone this config's 64-d latent saturates (82-92% of the entries within 1% of the bound in
  # trained agents, a near-binary code whose saturated entries pass 1/50 of a gradient or less); 'layer' keeps
  # it graded. With one env, five seeds: 48, 48, 39, 49, 47 of 50 final rooms (231/250) against 46, 38, 46, 45,
  # 37 (212/250), time to dock 12.0 s against 14.4 s; the shipped agent is its seed 3. With two envs it was not
  # measured, so it is not in this file.
  # decoder_net_arch=(128,): [measured] kept (docs/results/curves_cpu, 2026-12-21). AERRPolicy's image
  # default has no hidden layer in the decoder torso since that day (sharper offline recall); here,
  # seeds 0 and 1 with () docked 39 and 44 of 50 final rooms against 46 and 38, mean evaluation success
  # over 50-100k 0.57 against 0.80, and their own latents recalled no better.
  # recall_chain='none': [measured] one hop, AERRPolicy's default (docs/results/recall, section 16: chained
  # recall targets sharpened step-by-step recall in short offline fits and blurred a long one); every docking
  # figure above was measured with it, and docking with a chain was not measured.
  # conv_layers: [measured] four 4x4 stride-2 layers, AERRPolicy's image default from 2026-12-15 to 2026-12-23;
  # every docking figure above was measured with them. The default is now a 4x4 stride-4 patch layer and two
  # stride-2 layers (docs/results/recall, section 17: offline recall level, the 84 px update about 3x cheaper).
  # Here, seeds 0-2 (docs/results/curves_cpu, 2026-12-23): 44, 46, 43 of 50 final rooms (133/150) against
  # 48, 46, 49, mean evaluation success over 50-100k 0.53 against 0.85, 0.8 first reached 25-45k steps later,
  # at about 1.7x the env steps per second: not adopted.
  # The decoder mirrors those four stride-2 layers; the objective is AERRPolicy's image default (from
  # 2026-12-15; the sharp-recall ablations, docs/results/recall): a calibrated image variance, past
  # frames recalled from the lag head as data targets, latent bound 3. The
  # docking curves of docs/results/curves_cpu ran before, on the paper's objective and the
  # NatureCNN-like trunk; to run that configuration again add to policy_kwargs:
  #   conv_layers=[[8, 4], [4, 2], [3, 1], [3, 1]], likelihood='unit', obs_lags=()
  # A checkpoint keeps the policy_kwargs it was saved with: rl_zoo3 drops the config's on resume, so
  # runs started before latent_bound was added continue unbounded.
