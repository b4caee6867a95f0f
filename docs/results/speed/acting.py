"""
Where one acting step goes: ``predict`` with memory of AERR-SAC at the paper's 84 px settings against SB3
``SAC("CnnPolicy")``, interleaved medians, then a cProfile of each by function (docs/bench.md, "Acting").

    python docs/results/speed/acting.py --threads 1 --calls 300
"""

import argparse
import cProfile
import pstats
from typing import Any

import numpy as np
import torch as th

from sb3_aerr.bench.update import RandomImageEnv, aerr_model, interleaved, sb3_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--calls", type=int, default=300, help="predict calls timed and profiled per side")
    parser.add_argument("--top", type=int, default=12, help="functions listed per profile, by own time")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    aerr, sb3 = aerr_model(100), sb3_model(100)
    obs = RandomImageEnv().observation_space.sample()
    state: Any = None

    def aerr_predict() -> None:
        nonlocal state
        _, state = aerr.predict(obs, state, np.zeros(1, dtype=bool), deterministic=False)

    def sb3_predict() -> None:
        sb3.predict(obs, deterministic=False)

    times = interleaved({"aerr": aerr_predict, "sb3": sb3_predict}, args.calls)
    print(
        f"AERR predict {times['aerr'] * 1e3:.2f} ms  SB3 CnnPolicy predict {times['sb3'] * 1e3:.2f} ms  "
        f"ratio {times['aerr'] / times['sb3']:.2f}"
    )
    for name, fn in (("AERR", aerr_predict), ("SB3", sb3_predict)):
        profile = cProfile.Profile()
        profile.enable()
        for _ in range(args.calls):
            fn()
        profile.disable()
        print(f"\n== {name}, {args.calls} calls (profiled, so slower than above)")
        pstats.Stats(profile).sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
