"""
The image trunk and decoder alone, at 84 px, batch 64, one thread by default: forward, and forward plus backward,
for a few filter widths (docs/bench.md, "Cheaper variants of the stride-2 update" and "Narrower widths at the
paper's settings").

    python docs/results/speed/parts.py                                   # four stride-2 layers, 1 thread
    python docs/results/speed/parts.py --layers patch --threads 2         # the patch layers (the default)
"""

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_aerr.common.torch_layers import AERRCnnExtractor, ImageDecoder
from sb3_aerr.sac.policies import PATCH_LAYERS, STRIDE2_LAYERS

WIDTHS = ((32, 64, 64, 64), (16, 32, 64, 64), (16, 32, 32, 64), (8, 16, 32, 64))
PATCH_WIDTHS = ((32, 64, 64), (16, 32, 64), (32, 32, 32))


def median_ms(fn: Callable[[], object], repeats: int = 7) -> float:
    fn()
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def measure(
    widths: tuple[int, ...], batch: int = 64, conv_layers: tuple[tuple[int, int, int], ...] = STRIDE2_LAYERS
) -> tuple[float, float, float]:
    """Milliseconds of: the trunk's forward, its forward and backward, the decoder's forward and backward."""
    space = spaces.Box(0, 255, (1, 84, 84), np.uint8)
    images, hidden = th.rand(batch, 1, 84, 84), th.randn(batch, 512)
    trunk = AERRCnnExtractor(space, 512, widths, conv_layers=conv_layers)
    decoder = ImageDecoder(512, (1, 84, 84), widths, conv_layers=conv_layers)

    def trunk_forward() -> None:
        with th.no_grad():
            trunk(images)

    def trunk_step() -> None:
        trunk.zero_grad()
        trunk(images).sum().backward()

    def decoder_step() -> None:
        decoder.zero_grad()
        (decoder(hidden) - images).pow(2).mean().backward()

    return median_ms(trunk_forward), median_ms(trunk_step), median_ms(decoder_step)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layers", choices=("stride2", "patch"), default="stride2")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    layers, widths_list = (PATCH_LAYERS, PATCH_WIDTHS) if args.layers == "patch" else (STRIDE2_LAYERS, WIDTHS)
    for widths in widths_list:
        forward, step, decoder = measure(widths, conv_layers=layers)
        print(
            f"filters {widths}: trunk forward {forward:6.1f} ms, forward+backward {step:6.1f} ms; "
            f"decoder forward+backward {decoder:6.1f} ms",
            flush=True,
        )


if __name__ == "__main__":
    main()
