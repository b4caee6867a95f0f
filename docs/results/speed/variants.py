"""
Interleaved medians of ``model.train(3, 64)`` at 84 px: AERR-SAC variants against SB3 ``SAC("CnnPolicy")``
(docs/bench.md, "Cheaper variants of the stride-2 update").

    python docs/results/speed/variants.py --threads 2 --variants \\
        '{"default": {}, "bf16": {"conv_dtype": "bfloat16"}, "recall_q": {"recall_fraction": 0.25}}'

Each variant is a JSON dict of policy kwargs over AERRPolicy's defaults; the models are built and
filled as ``python -m sb3_aerr.bench update`` builds them (random 84x84 frames, no simulator).
"""

import argparse
import functools
import json

import torch as th

from sb3_aerr.bench.update import aerr_model, interleaved, sb3_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--variants", default='{"default": {}}', help="JSON: name -> policy kwargs")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--gradient-steps", type=int, default=3)
    parser.add_argument("--batch-size", type=int, default=64)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    variants = json.loads(args.variants)
    models = {"sb3": sb3_model(1200), **{name: aerr_model(1200, **kwargs) for name, kwargs in variants.items()}}
    steps = {name: functools.partial(m.train, args.gradient_steps, args.batch_size) for name, m in models.items()}
    times = interleaved(steps, args.repeats)
    print(f"torch threads {th.get_num_threads()}, batch {args.batch_size}, {args.gradient_steps} gradient steps a call")
    for name in models:
        per_update = times[name] / args.gradient_steps * 1e3
        print(f"{name:24s} {per_update:7.1f} ms an update  ratio to SB3 {times[name] / times['sb3']:.2f}", flush=True)


if __name__ == "__main__":
    main()
