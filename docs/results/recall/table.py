"""
Print the ablation rows of docs/results/recall/ablations/*.json as the markdown table of the README:
``python docs/results/recall/table.py [NAME ...]``, all rows or those named (in that order).
"""

import glob
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
COLUMNS = (
    ("updates", "updates"),
    ("ms_per_update", "ms / update"),
    ("psnr_all_frames", "every frame, dB"),
    ("psnr_last_frame", "s = 0, dB"),
    ("mse_dark_pixels", "dark-pixel MSE"),
    ("recall_jump_mse_dark_pixels", "dark-pixel MSE, recalled 0-32 back"),
)


def row(r: dict) -> str:
    cells = [f"`{r['name']}`"] + [str(r.get(key, "-")) for key, _ in COLUMNS]
    cells.insert(3, str(round(r["updates"] * r["ms_per_update"] / 1000)))  # the fit's CPU seconds, one thread
    for kind in ("jump", "step"):
        values = r[kind]
        cells.append(" / ".join(str(values[s]) for s in ("4", "8", "16", "32")))
        cells.append(f"**{r[f'{kind}_min']}**")
    if "imagine_mse" in r:
        k1 = "beats" if r["imagine_mse"][0] < r["last_frame_mse"][0] else "no"
        cells.append(f"{r['imagine_mse'][0]} vs {r['last_frame_mse'][0]} ({k1})")
    else:
        cells.append("- (no forward prior)")
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    rows = []
    names = sys.argv[1:]
    paths = [os.path.join(HERE, "ablations", f"{name}.json") for name in names] if names else None
    for path in paths or sorted(glob.glob(os.path.join(HERE, "ablations", "*.json"))):
        with open(path) as handle:
            rows.append(json.load(handle))
    header = ["run"] + [title for _, title in COLUMNS]
    header.insert(3, "fit, s")
    header += ["jump 4/8/16/32", "jump min", "step 4/8/16/32", "step min", "imagine k=1 vs last frame"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print(row(r))


if __name__ == "__main__":
    main()
