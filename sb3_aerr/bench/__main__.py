"""
``python -m sb3_aerr.bench NAME [args]``: run one benchmark (``all`` runs each with its defaults, except curves,
dock_probe and pomdp, which train for hours).
"""

import importlib
import sys

BENCHMARKS = {
    "env": "sb3_aerr.bench.env",
    "update": "sb3_aerr.bench.update",
    "learn": "sb3_aerr.bench.learn",
    "memory_probe": "sb3_aerr.bench.memory_probe",
    "curves": "sb3_aerr.bench.curves",
    "dock_probe": "sb3_aerr.bench.dock_probe",
    "pomdp": "sb3_aerr.bench.pomdp",
}
# These read or write a learning-curve run (hours): ``all`` leaves them out.
NEEDS_CURVES = ("curves", "dock_probe", "pomdp")


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        print("benchmarks:", ", ".join(BENCHMARKS))
        return
    name, rest = argv[0], argv[1:]
    names = [n for n in BENCHMARKS if n not in NEEDS_CURVES] if name == "all" else [name]
    for each in names:
        if each not in BENCHMARKS:
            raise SystemExit(f"unknown benchmark {each!r}; choose from {', '.join(BENCHMARKS)} or all")
        print(f"### {each}", flush=True)
        importlib.import_module(BENCHMARKS[each]).main(rest)


if __name__ == "__main__":
    main()
