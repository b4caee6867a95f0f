"""
The sharp-recall issue's plain-autoencoder anchor against the project's own image modules trained the
same way (docs/results/recall/README.md, section 7): which part of the 3-4 dB gap on the current
frame lies in the trunk and decoder, and which in AERR's objective.

    python docs/results/recall/plain_ae.py --models anchor --updates 1000
    python docs/results/recall/plain_ae.py --models ours ours_linear_out --updates 1000

Data as the issue's anchor: 20k frames of scripted RoombaDock64-v0 episodes with N(0, 0.1) action
noise (episode seeds 0, 1, ...), 2k held-out frames (seeds 1000, 1001, ...); a deterministic 64-d
bottleneck, the mean squared error on [0, 1], Adam 1e-3, batch 64, one thread. Prints one JSON line
per model: held-out PSNR every ``--every`` updates and the cost an update.
"""

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch as th
from torch import nn


def collect(n_frames: int, first_seed: int, noise: float = 0.1) -> np.ndarray:
    """``n_frames`` camera frames of scripted episodes, ``[N, 1, 64, 64]`` uint8."""
    import envs  # noqa: F401
    from envs.scripted import ScriptedDockingController

    env = gym.make("RoombaDock64-v0")
    controller = ScriptedDockingController()
    rng = np.random.default_rng(first_seed)
    frames, seed = [], first_seed
    while len(frames) < n_frames:
        obs, _ = env.reset(seed=seed)
        controller.reset(env.unwrapped)
        seed += 1
        done = False
        while not done and len(frames) < n_frames:
            frames.append(obs.transpose(2, 0, 1))
            action = np.clip(controller.act(obs, env.unwrapped) + noise * rng.standard_normal(2), -1, 1)
            obs, _, terminated, truncated, _ = env.step(action.astype(np.float32))
            done = terminated or truncated
    return np.stack(frames)


class Anchor(nn.Module):
    """The issue's plain AE: four 4x4 stride-2 convs (32-64-128-256), a 64-d code, mirrored transposed convs."""

    def __init__(self, code: int = 64, channels: tuple[int, ...] = (32, 64, 128, 256)) -> None:
        super().__init__()
        chans = [1, *channels]
        enc: list[nn.Module] = []
        for a, b in zip(chans[:-1], chans[1:], strict=True):
            enc += [nn.Conv2d(a, b, 4, 2, 1), nn.ReLU()]
        self.encoder = nn.Sequential(*enc, nn.Flatten(), nn.Linear(chans[-1] * 4 * 4, code))
        dec: list[nn.Module] = [nn.Linear(code, chans[-1] * 4 * 4), nn.ReLU(), nn.Unflatten(1, (chans[-1], 4, 4))]
        rev = chans[::-1]
        for i, (a, b) in enumerate(zip(rev[:-1], rev[1:], strict=True)):
            dec.append(nn.ConvTranspose2d(a, b, 4, 2, 1))
            dec.append(nn.ReLU() if i < 3 else nn.Sigmoid())
        self.decoder = nn.Sequential(*dec)

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.decoder(self.encoder(x))


class Ours(nn.Module):
    """sb3_aerr's image trunk and decoder (AERRPolicy's stride-2 image layers) at memory.fit's 64 px sizes, joined
    by a deterministic 64-d code."""

    def __init__(
        self, code: int = 64, bounded: bool = True, channels: tuple[int, ...] = (16, 32, 64, 128), stride2: bool = True
    ) -> None:
        super().__init__()
        from gymnasium import spaces

        from sb3_aerr.common.torch_layers import CONV_LAYERS, AERRCnnExtractor, ImageDecoder
        from sb3_aerr.sac.policies import STRIDE2_LAYERS

        layers = STRIDE2_LAYERS if stride2 else CONV_LAYERS  # AERRPolicy's image default, or the NatureCNN-like
        space = spaces.Box(0, 255, (1, 64, 64), np.uint8)
        self.trunk = AERRCnnExtractor(space, features_dim=256, channels=channels, conv_layers=layers)
        self.code = nn.Linear(256, code)
        self.decoder = ImageDecoder(code, (1, 64, 64), channels=channels, bounded=bounded, conv_layers=layers)

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.decoder(self.code(self.trunk(x)))


def ours_convt_out() -> "Ours":
    """Ours with the image layer a 4x4 stride-2 transposed conv (the anchor's) instead of the sub-pixel conv."""
    from sb3_aerr.common.torch_layers import SubPixelUpsample

    model = Ours()
    layers = list(model.decoder.deconv)
    i = next(k for k, layer in enumerate(layers) if isinstance(layer, SubPixelUpsample))
    layers[i] = nn.ConvTranspose2d(layers[i].conv.in_channels, 1, 4, 2, 1)
    model.decoder.deconv = nn.Sequential(*layers)
    return model


def ours_linear_features() -> "Ours":
    """Ours without the ReLU after the trunk's 256-d linear layer."""
    model = Ours()
    model.trunk.linear = nn.Sequential(model.trunk.linear[0])
    return model


MODELS = {
    "anchor": Anchor,
    "anchor_narrow": lambda: Anchor(channels=(16, 32, 64, 128)),  # the anchor with our filters
    "ours": Ours,
    "ours_linear_out": lambda: Ours(bounded=False),  # no sigmoid on the decoded image
    "ours_nature": lambda: Ours(stride2=False),  # the NatureCNN-like layers of before the recall work
    "ours_wide": lambda: Ours(channels=(32, 64, 128, 256)),  # our modules with the anchor's filters
    "ours_convt_out": ours_convt_out,
    "ours_linear_features": ours_linear_features,
}


def psnr(mse: float) -> float:
    return float(10 * np.log10(1.0 / mse))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", nargs="+", default=["anchor", "ours"], choices=list(MODELS))
    parser.add_argument("--updates", type=int, default=1000)
    parser.add_argument("--every", type=int, default=250)
    parser.add_argument("--frames", type=int, default=20_000)
    args = parser.parse_args()
    th.set_num_threads(1)
    th.manual_seed(0)
    train = th.as_tensor(collect(args.frames, 0)).float() / 255.0
    test = th.as_tensor(collect(2000, 1000)).float() / 255.0
    for name in args.models:
        th.manual_seed(0)
        model = MODELS[name]()
        optimizer = th.optim.Adam(model.parameters(), lr=1e-3)
        rng = np.random.default_rng(0)
        scores, seconds = {}, 0.0
        for update in range(1, args.updates + 1):
            batch = train[rng.integers(0, len(train), 64)]
            start = time.perf_counter()
            loss = ((model(batch) - batch) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            seconds += time.perf_counter() - start
            if update % args.every == 0:
                with th.no_grad():
                    mse = float(np.mean([((model(c) - c) ** 2).mean().item() for c in test.split(250)]))
                scores[update] = round(psnr(mse), 2)
        cost = round(1000 * seconds / args.updates, 1)
        print(json.dumps({"model": name, "held_out_psnr": scores, "ms_per_update": cost}))


if __name__ == "__main__":
    main()
