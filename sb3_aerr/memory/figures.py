"""
Figures of the memory tools: image strips like the AERR paper's figures 1 and 5 (uint8 RGB
arrays, written as PNG or logged to tensorboard) and matplotlib plots of the metrics.
"""

from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_aerr.memory.associate import Association
from sb3_aerr.memory.episodes import EpisodeRecord
from sb3_aerr.memory.imagine import Imagination
from sb3_aerr.memory.metrics import Table
from sb3_aerr.memory.recall import Recollection

# Colours of the strips' background and of the marks on frames past a recalled episode start.
BACKGROUND = (40, 40, 48)
INVALID = (160, 40, 40)


def image_part(obs: Any) -> np.ndarray:
    """The image part of observations (the first image of a dict) ``[..., C, H, W]``."""
    if isinstance(obs, dict):
        for value in obs.values():
            if value.ndim >= 3 and value.dtype == np.uint8:
                return value
        raise ValueError("the observations have no uint8 image part to draw")
    if obs.dtype != np.uint8 or obs.ndim < 3:
        raise ValueError(f"strips need uint8 image observations, got {obs.dtype} of shape {obs.shape}")
    return obs


def to_rgb(frame: np.ndarray) -> np.ndarray:
    """A channel-first uint8 frame ``[C, H, W]`` as RGB ``[H, W, 3]`` (gray replicated; other C: first channel)."""
    if frame.ndim != 3:
        raise ValueError(f"a frame must be [C, H, W], got shape {frame.shape}")
    if frame.shape[0] == 3:
        return np.ascontiguousarray(np.moveaxis(frame, 0, -1))
    return np.repeat(frame[0][..., None], 3, axis=-1)


def grid(rows: Sequence[Sequence[np.ndarray | None]], scale: int = 2, pad: int = 2) -> np.ndarray:
    """
    Tile channel-first uint8 frames into one RGB image ``[H, W, 3]``; ``None`` leaves a gap.

    :param rows: rows of frames ``[C, H, W]`` (all the same size)
    :param scale: nearest-neighbour upscaling of each frame
    :param pad: pixels between frames
    """
    frames = [f for row in rows for f in row if f is not None]
    if not frames:
        raise ValueError("grid needs at least one frame")
    h, w = frames[0].shape[1] * scale, frames[0].shape[2] * scale
    n_cols = max(len(row) for row in rows)
    out = np.empty((len(rows) * (h + pad) + pad, n_cols * (w + pad) + pad, 3), dtype=np.uint8)
    out[:] = BACKGROUND
    for i, row in enumerate(rows):
        for j, frame in enumerate(row):
            if frame is None:
                continue
            rgb = to_rgb(frame).repeat(scale, axis=0).repeat(scale, axis=1)
            y, x = pad + i * (h + pad), pad + j * (w + pad)
            out[y : y + h, x : x + w] = rgb
    return out


def _mark_invalid(frame: np.ndarray) -> np.ndarray:
    """A frame with a red border (recalled past the decoded episode start)."""
    rgb = to_rgb(frame).copy()
    rgb[:2], rgb[-2:], rgb[:, :2], rgb[:, -2:] = INVALID, INVALID, INVALID, INVALID
    return np.moveaxis(rgb, -1, 0)


def recall_strip(
    record: EpisodeRecord | None,
    recollection: Recollection,
    index: int = 0,
    every: int = 1,
    max_frames: int = 33,
    scale: int = 2,
) -> np.ndarray:
    """
    Figure 1: the true episode (top row, when given) over the recalled frames (bottom row), in
    time order, ending at ``O_T`` on the right. Recalled frames past a decoded first step have
    a red border.

    :param record: the recorded episode that ``recollection[index]`` started from (its last step), or ``None``
    :param recollection: the output of :func:`~sb3_aerr.memory.recall.recall`
    :param index: which episode of the batch
    :param every: draw one step back in ``every``
    :param max_frames: most columns
    :param scale: upscaling of each frame
    """
    recalled = image_part(recollection.observations)[index]  # [S, C, H, W]
    chosen = [i for i, s in enumerate(recollection.steps_back) if s % every == 0][:max_frames][::-1]
    bottom = [recalled[i] if recollection.valid[index, i] else _mark_invalid(recalled[i]) for i in chosen]
    rows: list[list[np.ndarray | None]] = [list(bottom)]
    if record is not None:
        true = image_part(record.observations)
        last = record.length - 1
        top = [
            true[last - int(recollection.steps_back[i])] if int(recollection.steps_back[i]) <= last else None
            for i in chosen
        ]
        rows.insert(0, top)
    return grid(rows, scale)


def imagine_strip(
    imagination: Imagination,
    index: int = 0,
    true_frames: np.ndarray | None = None,
    max_samples: int = 4,
    every: int = 1,
    scale: int = 2,
) -> np.ndarray:
    """
    Figure 5: imagined episodes, one row per sample, the start on the left; the true frames on
    top when given (imagination with the true actions).

    :param imagination: the output of :func:`~sb3_aerr.memory.imagine.imagine`
    :param index: which start of the batch
    :param true_frames: ``[H + 1, C, H, W]`` true frames from the start, if known
    :param max_samples: most sample rows
    :param every: draw one step in ``every``
    :param scale: upscaling of each frame
    """
    frames = image_part(imagination.observations)[index]  # [N, H + 1, C, H, W]
    steps = list(range(0, frames.shape[1], every))
    rows: list[list[np.ndarray | None]] = [
        [frames[n, h] for h in steps] for n in range(min(max_samples, frames.shape[0]))
    ]
    if true_frames is not None:
        rows.insert(0, [true_frames[h] if h < len(true_frames) else None for h in steps])
    return grid(rows, scale)


def associate_figure(
    query: np.ndarray,
    association: Association,
    recollection: Recollection,
    imagination: Imagination | None = None,
    index: int = 0,
    max_samples: int = 3,
    scale: int = 2,
    truth: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """
    The associative memory: for each latent sampled from ``p(Z | O)`` for the query frame (left
    column), a row of its recalled past (time order, ending at the association) followed by
    its imagined future.

    :param query: the query frame ``[C, H, W]``
    :param association: the output of :func:`~sb3_aerr.memory.associate.associate`
    :param recollection: recall from ``association.latents[index]`` (one batch row per sample)
    :param imagination: imagination from the same latents (``n_samples=1``), if any
    :param index: which query of the association (for the row count only)
    :param max_samples: most rows
    :param scale: upscaling of each frame
    :param truth: the true frames before (time order, ending at the query) and after the query,
        drawn as a top row aligned with the samples
    """
    n = min(max_samples, association.latents.shape[1])
    past = image_part(recollection.observations)  # [N, S, C, H, W]
    rows: list[list[np.ndarray | None]] = []
    for j in range(n):
        row: list[np.ndarray | None] = [query, None]
        row += [past[j, i] for i in range(past.shape[1] - 1, -1, -1)]
        if imagination is not None:
            future = image_part(imagination.observations)[j, 0]  # [H + 1, C, H, W]
            row += [None] + [future[h] for h in range(1, future.shape[0])]
        rows.append(row)
    if truth is not None:
        before, after = truth
        n_past = past.shape[1]
        top: list[np.ndarray | None] = [None, None] + [None] * (n_past - len(before)) + list(before)
        if imagination is not None:
            top += [None] + list(after)
        rows.insert(0, top)
    return grid(rows, scale)


def save_png(image: np.ndarray, path: str) -> None:
    """Write an RGB uint8 image."""
    import imageio.v2 as imageio

    imageio.imwrite(path, image)


def plot_recall_errors(table: Table, title: str = "recall error against steps back", jump: Table | None = None) -> Any:
    """
    A matplotlib figure: recall MSE and PSNR against steps back, with both references.

    :param table: :func:`~sb3_aerr.memory.metrics.recall_errors` (step by step)
    :param title: the title
    :param jump: the same with lag jumps, drawn as a second recall curve
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (ax_mse, ax_psnr) = plt.subplots(1, 2, figsize=(11, 4))
    s = table["steps_back"]
    for key, label, style in (
        ("", "recall", "-o"),
        ("_mean_frame", "mean frame of the buffer", "--"),
        ("_current_frame", "current frame repeated", ":"),
    ):
        ax_mse.plot(s, table["mse" + key], style, label=label, markersize=3)
        ax_psnr.plot(s, table["psnr" + key], style, label=label, markersize=3)
        if jump is not None and key == "":
            ax_mse.plot(jump["steps_back"], jump["mse"], "-^", label="recall, lag jumps", markersize=3)
            ax_psnr.plot(jump["steps_back"], jump["psnr"], "-^", label="recall, lag jumps", markersize=3)
    ax_mse.set_yscale("log")
    ax_mse.set_xlabel("steps back s")
    ax_mse.set_title("step by step: the lag-1 head; jumps: largest lags first", fontsize=9)
    ax_mse.set_ylabel("MSE of O_{T-s} (pixels in [0, 1])")
    ax_psnr.set_xlabel("steps back s")
    ax_psnr.set_ylabel("PSNR (dB)")
    for ax in (ax_mse, ax_psnr):
        ax.axvline(32, color="gray", linewidth=0.5)
        ax.grid(alpha=0.3)
    ax_mse.legend()
    figure.suptitle(f"{title} (n episodes at s=0: {table['n'][0] if table['n'] else 0})")
    figure.tight_layout()
    return figure


def plot_imagine_errors(table: Table, title: str = "imagination with the true actions") -> Any:
    """A matplotlib figure: k-step prediction MSE against k, with "the last frame stays"."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, ax = plt.subplots(figsize=(6, 4))
    ax.plot(table["k"], table["mse"], "-o", label="forward prior mean", markersize=3)
    ax.plot(table["k"], table["mse_sampled"], "-s", label="forward prior samples", markersize=3)
    ax.plot(table["k"], table["mse_last_frame"], ":", label="the last frame stays")
    ax.set_xlabel("k (steps ahead)")
    ax.set_ylabel("MSE of O_{t+k}")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    figure.tight_layout()
    return figure
