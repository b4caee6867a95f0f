"""
Memory tools of AERR (the paper's uses 2-4 and figures 1 and 5), on a trained AERR-SAC model:

- :func:`recall`: decode ``Z_T`` back into the episode that led to it, step by step or with lag jumps;
- :func:`imagine`: roll the forward prior ``p(Z_{t+1} | Z_t, A_t)`` and decode the imagined observations;
- :func:`associate`: sample latents from the associative prior ``p(Z_t | O_t)``, to recall or imagine from;
- :func:`record_episodes`: episodes with the agent's latents ``mu_t``, the ground truth of the metrics
  in :mod:`sb3_aerr.memory.metrics`; figures in :mod:`sb3_aerr.memory.figures`;
  :class:`MemoryLogCallback` logs both to tensorboard during training.

``python -m sb3_aerr.memory --model MODEL.zip --env RoombaDock-v0 --out DIR`` writes the figures and metrics
(the env must give the model's observation space: ``--env-kwargs '{"image_size": 36}'`` for the CPU config's models).
"""

from sb3_aerr.memory.associate import Association, associate
from sb3_aerr.memory.callbacks import MemoryLogCallback
from sb3_aerr.memory.episodes import EpisodeRecord, buffer_episodes, encode_episode, record_episodes
from sb3_aerr.memory.imagine import Imagination, imagine
from sb3_aerr.memory.metrics import associate_errors, imagine_errors, recall_errors
from sb3_aerr.memory.recall import Recollection, hop_parent, recall

__all__ = [
    "Association",
    "EpisodeRecord",
    "Imagination",
    "MemoryLogCallback",
    "Recollection",
    "associate",
    "associate_errors",
    "buffer_episodes",
    "encode_episode",
    "hop_parent",
    "imagine",
    "imagine_errors",
    "recall",
    "recall_errors",
    "record_episodes",
]
