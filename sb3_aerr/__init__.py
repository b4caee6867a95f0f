"""sb3-aerr: Auto-Encoding Recurrent Representations (AERR) for Stable-Baselines3."""

import os

import envs  # noqa: F401  (registers RoombaDock-v0 and its variants by entry-point string; no PyBullet import)

if not hasattr(envs, "register_envs"):  # another project's top-level `envs` (a common name) came first on sys.path
    raise ImportError(
        f"sb3_aerr needs its own `envs` package, but `import envs` found {getattr(envs, '__file__', envs)!r}: "
        "run from another folder, or put sb3-aerr's install first on sys.path"
    )
from sb3_aerr.common.buffers import AERRReplayBuffer
from sb3_aerr.sac import SAC, AERRPolicy, SharedCnnSACPolicy

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as file_handler:
    __version__ = file_handler.read().strip()

__all__ = ["SAC", "AERRPolicy", "AERRReplayBuffer", "SharedCnnSACPolicy", "__version__"]
