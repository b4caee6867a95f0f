"""
The image trunk and decoder alone, at 84 px, batch 64, one thread: forward, and forward plus backward,
for a few filter widths (docs/bench.md, "Cheaper variants of the stride-2 update").

    python docs/results/speed/parts.py
"""

import statistics
import time
from collections.abc import Callable

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_aerr.common.torch_layers import AERRCnnExtractor, ImageDecoder
from sb3_aerr.sac.policies import STRIDE2_LAYERS

WIDTHS = ((32, 64, 64, 64), (16, 32, 64, 64), (16, 32, 32, 64), (8, 16, 32, 64))


def median_ms(fn: Callable[[], object], repeats: int = 7) -> float:
    fn()
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def measure(widths: tuple[int, ...], batch: int = 64) -> tuple[float, float, float]:
    """Milliseconds of: the trunk's forward, its forward and backward, the decoder's forward and backward."""
    space = spaces.Box(0, 255, (1, 84, 84), np.uint8)
    images, hidden = th.rand(batch, 1, 84, 84), th.randn(batch, 512)
    trunk = AERRCnnExtractor(space, 512, widths, conv_layers=STRIDE2_LAYERS)
    decoder = ImageDecoder(512, (1, 84, 84), widths, conv_layers=STRIDE2_LAYERS)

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
    th.set_num_threads(1)
    for widths in WIDTHS:
        forward, step, decoder = measure(widths)
        print(
            f"filters {widths}: trunk forward {forward:6.1f} ms, forward+backward {step:6.1f} ms; "
            f"decoder forward+backward {decoder:6.1f} ms",
            flush=True,
        )


if __name__ == "__main__":
    main()
