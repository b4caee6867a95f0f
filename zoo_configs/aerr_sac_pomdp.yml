# AERR-SAC on pomdp-baselines' tasks (Ni et al. 2022; registered by `import envs`: "-P" keeps only
# the positions of the observation, "-V" only the velocities), with AERRPolicy's own defaults:
#   python -m sb3_aerr.train --algo aerr_sac --env LunarLanderContinuous-P-v0 -conf zoo_configs/aerr_sac_pomdp.yml
# The figures below are from the POMDP benchmark (python -m sb3_aerr.bench pomdp), which trains
# the same models; docs/results/pomdp/README.md gives the commands, every seed and the baselines.
# Origins: [SB3] Stable-Baselines3 2.9.2 SAC defaults; [zoo] rl-baselines3-zoo's tuned SAC
# hyperparameters for the fully observed env (hyperparams/sac.yml); [measured] on the 2-core CPU
# machine, docs/results/pomdp (section); [choice] set here.
Pendulum-P-v0:                 # Pendulum-v1 observed as (cos th, sin th)
  n_timesteps: 20000           # [measured] full-state SAC's plateau; AERR-SAC 0.99 of it (5 seeds, section 23)
  policy: AERRPolicy
  buffer_size: 20000           # [choice] every step of the run
  learning_starts: 100         # [SB3]
  batch_size: 256              # [SB3]
  learning_rate: !!float 3e-4  # [SB3]
  gamma: 0.99                  # [SB3]
  tau: 0.005                   # [SB3]
  train_freq: 1                # [SB3]
  gradient_steps: 1            # [SB3]

Pendulum-V-v0:                 # Pendulum-v1 observed as the angular velocity alone
  n_timesteps: 30000           # [measured] AERR-SAC 0.91 of full-state SAC at 30k (8 seeds, section 23)
  policy: AERRPolicy
  buffer_size: 30000           # [choice] every step of the run
  learning_starts: 100         # [SB3]
  batch_size: 256              # [SB3]
  learning_rate: !!float 3e-4  # [SB3]
  gamma: 0.99                  # [SB3]
  tau: 0.005                   # [SB3]
  train_freq: 1                # [SB3]
  gradient_steps: 1            # [SB3]

# LunarLander: with SB3's SAC defaults full-state SAC itself hovers near -20 to 250k here
# (section 24); rl-baselines3-zoo's settings make it land from 50-60k (section 26). AERR-SAC gets
# the same settings. The learning rate is constant (the zoo decays it linearly, lin_7.3e-4), as
# the benchmark measured it.
LunarLanderContinuous-P-v0:    # LunarLanderContinuous-v3 as (x, y, angle, leg contacts): no velocities
  n_timesteps: 300000          # [measured] tuned full-state SAC's plateau, 250-300k on three seeds (section 29)
  policy: AERRPolicy
  buffer_size: 300000          # [choice] every step of the run (the zoo: 1e6)
  learning_starts: 10000       # [zoo]
  batch_size: 256              # [zoo] [SB3]
  learning_rate: !!float 7.3e-4  # [zoo] constant
  gamma: 0.99                  # [zoo] [SB3]
  tau: 0.01                    # [zoo]
  train_freq: 1                # [zoo] [SB3]
  gradient_steps: 1            # [zoo] [SB3]
  policy_kwargs: "dict(net_arch=[400, 300])"  # [zoo] SAC's actor and critic; the memory keeps its defaults

LunarLanderContinuous-V-v0:    # as (vx, vy, angular velocity, leg contacts): no positions, no angle
  n_timesteps: 300000          # [choice] as for -P (the same full-state oracle; section 29)
  policy: AERRPolicy
  buffer_size: 300000          # [choice] every step of the run
  learning_starts: 10000       # [zoo]
  batch_size: 256              # [zoo] [SB3]
  learning_rate: !!float 7.3e-4  # [zoo] constant
  gamma: 0.99                  # [zoo] [SB3]
  tau: 0.01                    # [zoo]
  train_freq: 1                # [zoo] [SB3]
  gradient_steps: 1            # [zoo] [SB3]
  policy_kwargs: "dict(net_arch=[400, 300])"  # [zoo]
