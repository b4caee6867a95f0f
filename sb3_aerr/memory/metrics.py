"""
Measures of the memory tools against ground truth and against trivial references.

Errors are mean squared errors in the scale of SB3's preprocessing (images in [0, 1]), averaged
over pixels and then over frames; PSNR is ``10 log10(1 / MSE)`` of that mean (images only).

- :func:`recall_errors`: per step back ``s``, the recalled ``O_{T-s}`` against the true frame,
  from ``Z_T`` at the last step of each episode; references: the mean frame of the replay
  buffer, and the current frame ``O_T`` repeated.
- :func:`imagine_errors`: ``k``-step prediction with the true actions, from the true ``mu_t``,
  against "the last frame stays" (``O_t`` as the prediction of ``O_{t+k}``).
- :func:`associate_errors`: the distance of latents from ``p(Z_t | O_t)`` to the true ``mu_t``,
  against latents drawn at random from the buffer, and recall from an associated latent.
"""

import csv
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_aerr.memory.associate import associate
from sb3_aerr.memory.episodes import (
    EpisodeRecord,
    aerr_policy,
    is_image_part,
    observation_parts,
    split_obs,
    to_unit_scale,
)
from sb3_aerr.memory.imagine import imagine
from sb3_aerr.memory.recall import recall

Table = dict[str, list[float]]


def psnr(mse: float) -> float:
    """Peak signal-to-noise ratio (dB) of a mean squared error on [0, 1] images (NaN for a NaN error)."""
    if math.isnan(mse):
        return float("nan")  # a diverged model: never read as a perfect one
    return float(10.0 * math.log10(1.0 / mse)) if mse > 0 else float("inf")


def _frame_errors(policy: Any, predicted: dict[str, np.ndarray], true: dict[str, np.ndarray]) -> np.ndarray:
    """Mean squared error of each frame, summed over observation parts ``[N]``."""
    total = None
    for key in true:
        p = to_unit_scale(policy, key, predicted[key])
        t = to_unit_scale(policy, key, true[key])
        err = ((p - t) ** 2).reshape(p.shape[0], -1).mean(axis=1)
        total = err if total is None else total + err
    assert total is not None
    return total


def _has_images(policy: Any) -> bool:
    return all(is_image_part(policy, part) for part in observation_parts(policy.aerr.observation_space).values())


def mean_frame(model: Any, episodes: Sequence[EpisodeRecord] = (), max_rows: int = 20_000) -> dict[str, np.ndarray]:
    """
    The mean observation of the model's replay buffer (in [0, 1] for images), or of the
    recorded episodes when the buffer is empty or absent.

    :param model: an AERR-SAC model (or its policy, which has no buffer)
    :param episodes: recorded episodes, the fallback
    :param max_rows: most buffer rows averaged (the latest ones)
    :return: one mean per observation part ``[*obs_shape]``
    """
    policy = aerr_policy(model)
    buffer = getattr(model, "replay_buffer", None)
    if buffer is not None and buffer.size() > 0:
        size = buffer.size()
        rows = np.arange(size) if size <= max_rows else np.sort((buffer.pos - 1 - np.arange(max_rows)) % size)
        means = {}
        for buffer_key, array in buffer.observations.items():
            key = buffer_key or "obs"
            chunks = [
                to_unit_scale(policy, key, array[rows[i : i + 1000]]).mean(axis=(0, 1))
                for i in range(0, len(rows), 1000)
            ]
            weights = [len(rows[i : i + 1000]) for i in range(0, len(rows), 1000)]
            means[key] = np.average(np.stack(chunks), axis=0, weights=weights).astype(np.float32)
        return means
    if not episodes:
        raise ValueError("mean_frame needs a model with a filled replay buffer, or recorded episodes")
    parts = [split_obs(policy, record.observations) for record in episodes]
    return {key: np.concatenate([to_unit_scale(policy, key, p[key]) for p in parts]).mean(axis=0) for key in parts[0]}


def random_buffer_latents(model: Any, n: int, episodes: Sequence[EpisodeRecord] = (), seed: int = 0) -> np.ndarray:
    """``n`` latents drawn uniformly from the replay buffer (or from the recorded episodes) ``[n, D]``."""
    rng = np.random.default_rng(seed)
    buffer = getattr(model, "replay_buffer", None)
    if buffer is not None and buffer.size() > 0:
        rows = rng.integers(0, buffer.size(), n)
        envs = rng.integers(0, buffer.n_envs, n)
        return buffer.latents[rows, envs].astype(np.float32)
    if not episodes:
        raise ValueError("random_buffer_latents needs a model with a filled replay buffer, or recorded episodes")
    pool = np.concatenate([record.latents for record in episodes])
    return pool[rng.integers(0, len(pool), n)]


def recall_errors(
    model: Any,
    episodes: Sequence[EpisodeRecord],
    max_steps_back: int = 64,
    jump: bool = False,
    reference_frame: dict[str, np.ndarray] | None = None,
) -> Table:
    """
    Recall error against steps back, from ``Z_T`` at the last step of each episode.

    A step back ``s`` counts the episodes that are longer than ``s`` (``n``); all of them,
    whether or not the recall decoded a first step before (no early stop).

    :param model: an AERR-SAC model
    :param episodes: recorded episodes (:func:`~sb3_aerr.memory.episodes.record_episodes`)
    :param max_steps_back: the last step back measured
    :param jump: recall with lag jumps (see :func:`~sb3_aerr.memory.recall.recall`)
    :param reference_frame: the mean-frame reference (default: :func:`mean_frame` of the model)
    :return: columns ``steps_back``, ``n``, ``mse``, ``psnr``, ``mse_mean_frame``, ``psnr_mean_frame``,
        ``mse_current_frame``, ``psnr_current_frame``, ``latent_error`` (``||Z - mu|| / ||mu||`` of the
        recalled latent against the recorded ``mu_{T-s}``) and ``first_prob`` (mean decoded first-step
        probability; the true first step is at ``s = T - 1``)
    """
    policy = aerr_policy(model)
    if not episodes:
        raise ValueError("recall_errors needs at least one recorded episode")
    reference = reference_frame if reference_frame is not None else mean_frame(model, episodes)
    steps = min(max_steps_back, max(record.length for record in episodes) - 1)
    result = recall(model, list(episodes), max_steps=steps, jump=jump, stop_at_first=False)
    recalled = split_obs(policy, result.observations)  # [B, S, ...]
    table: Table = {k: [] for k in ("steps_back", "n", "mse", "psnr", "mse_mean_frame", "psnr_mean_frame")}
    table.update({k: [] for k in ("mse_current_frame", "psnr_current_frame", "latent_error", "first_prob")})
    images = _has_images(policy)
    for s in range(steps + 1):
        chosen = [i for i, record in enumerate(episodes) if record.length > s]
        true = {key: [] for key in recalled}  # type: dict[str, list[np.ndarray]]
        current = {key: [] for key in recalled}  # type: dict[str, list[np.ndarray]]
        for i in chosen:
            parts = split_obs(policy, episodes[i].observations)
            T = episodes[i].length - 1
            for key in recalled:
                true[key].append(parts[key][T - s])
                current[key].append(parts[key][T])
        true_np = {key: np.stack(value) for key, value in true.items()}
        predicted = {key: value[chosen, s] for key, value in recalled.items()}
        mean_ref = {key: np.broadcast_to(reference[key], true_np[key].shape) for key in true_np}
        mse = float(_frame_errors(policy, predicted, true_np).mean())
        mse_mean = float(_frame_errors(policy, mean_ref, true_np).mean())
        mse_current = float(_frame_errors(policy, {k: np.stack(v) for k, v in current.items()}, true_np).mean())
        true_latents = np.stack([episodes[i].latents[episodes[i].length - 1 - s] for i in chosen])
        distance = np.linalg.norm(result.latents[chosen, s] - true_latents, axis=1)
        table["steps_back"].append(s)
        table["n"].append(len(chosen))
        table["mse"].append(mse)
        table["mse_mean_frame"].append(mse_mean)
        table["mse_current_frame"].append(mse_current)
        for name, value in (("psnr", mse), ("psnr_mean_frame", mse_mean), ("psnr_current_frame", mse_current)):
            table[name].append(psnr(value) if images else float("nan"))
        table["latent_error"].append(float((distance / (np.linalg.norm(true_latents, axis=1) + 1e-8)).mean()))
        table["first_prob"].append(float(result.first_probs[chosen, s].mean()))
    return table


def imagine_errors(
    model: Any,
    episodes: Sequence[EpisodeRecord],
    horizon: int = 8,
    stride: int = 4,
    n_samples: int = 4,
    seed: int = 0,
) -> Table:
    """
    ``k``-step prediction error of imagination with the true actions, from the recorded
    ``mu_t`` at every ``stride``-th step ``t`` that has ``horizon`` steps after it.

    :param model: an AERR-SAC model with the forward prior
    :param episodes: recorded episodes
    :param horizon: the largest ``k``
    :param stride: distance between starting steps
    :param n_samples: sampled rollouts per start (for ``mse_sampled``)
    :param seed: seed of the sampling
    :return: columns ``k``, ``n`` (starts), ``mse`` (following the prior's mean), ``mse_sampled``
        (mean over sampled rollouts), ``mse_last_frame`` (``O_t`` as the prediction) and the
        matching ``psnr`` columns
    """
    policy = aerr_policy(model)
    if stride < 1:
        raise ValueError(f"stride must be at least 1, got {stride!r}")
    starts = [(i, t) for i, r in enumerate(episodes) for t in range(0, r.length - horizon, stride)]
    if not starts:
        raise ValueError(f"no recorded episode is longer than the horizon {horizon}")
    latents = np.stack([episodes[i].latents[t] for i, t in starts])
    actions = np.stack([episodes[i].actions[t : t + horizon] for i, t in starts])  # [B, H, A]
    mean_run = imagine(model, latents, horizon, 1, actions, sample=False, seed=seed)
    sampled = imagine(model, latents, horizon, n_samples, actions, sample=True, seed=seed)
    mean_obs, sampled_obs = split_obs(policy, mean_run.observations), split_obs(policy, sampled.observations)
    table: Table = {k: [] for k in ("k", "n", "mse", "psnr", "mse_sampled", "psnr_sampled")}
    table.update({"mse_last_frame": [], "psnr_last_frame": []})
    images = _has_images(policy)
    for k in range(horizon + 1):
        true, last = {}, {}
        for key in mean_obs:
            parts = [split_obs(policy, episodes[i].observations)[key] for i, _ in starts]
            true[key] = np.stack([p[t + k] for p, (_, t) in zip(parts, starts, strict=True)])
            last[key] = np.stack([p[t] for p, (_, t) in zip(parts, starts, strict=True)])
        mse = float(_frame_errors(policy, {key: v[:, 0, k] for key, v in mean_obs.items()}, true).mean())
        errors = [
            _frame_errors(policy, {key: v[:, j, k] for key, v in sampled_obs.items()}, true) for j in range(n_samples)
        ]
        mse_sampled = float(np.mean(errors))
        mse_last = float(_frame_errors(policy, last, true).mean())
        table["k"].append(k)
        table["n"].append(len(starts))
        for name, value in (("mse", mse), ("mse_sampled", mse_sampled), ("mse_last_frame", mse_last)):
            table[name].append(value)
            table["psnr" + name[3:]].append(psnr(value) if images else float("nan"))
    return table


def associate_errors(
    model: Any,
    episodes: Sequence[EpisodeRecord],
    n_samples: int = 8,
    stride: int = 4,
    max_steps_back: int = 16,
    seed: int = 0,
) -> dict[str, Any]:
    """
    How close ``p(Z_t | O_t)`` comes to the true ``mu_t``, and how well recall works from it.

    :param model: an AERR-SAC model with the associative prior
    :param episodes: recorded episodes
    :param n_samples: latents sampled per observation
    :param stride: distance between the steps measured
    :param max_steps_back: steps back of the recall from the associated latent
    :param seed: seed of the sampling and of the random reference
    :return: ``distance_sampled`` (mean ``||Z - mu_t||`` over samples), ``distance_mean`` (of the
        prior's mean), ``distance_random`` (of latents drawn from the buffer), ``latent_norm``
        (mean ``||mu_t||``), ``n``, and ``recall`` (columns ``steps_back``, ``mse_true_latent``,
        ``mse_associated`` from the prior's mean at the last step, ``mse_mean_frame``)
    """
    policy = aerr_policy(model)
    if stride < 1:
        raise ValueError(f"stride must be at least 1, got {stride!r}")
    steps = [(i, t) for i, r in enumerate(episodes) for t in range(0, r.length, stride)]
    if not steps:
        raise ValueError("associate_errors needs at least one recorded episode")
    parts = [split_obs(policy, record.observations) for record in episodes]
    obs = {key: np.stack([parts[i][key][t] for i, t in steps]) for key in parts[0]}
    query = obs if isinstance(episodes[0].observations, dict) else obs["obs"]
    assoc = associate(model, query, n_samples=n_samples, seed=seed)
    true = np.stack([episodes[i].latents[t] for i, t in steps])  # [B, D]
    random = random_buffer_latents(model, len(steps) * n_samples, episodes, seed).reshape(len(steps), n_samples, -1)
    out: dict[str, Any] = {
        "n": len(steps),
        "distance_sampled": float(np.linalg.norm(assoc.latents - true[:, None], axis=-1).mean()),
        "distance_mean": float(np.linalg.norm(assoc.mean - true, axis=-1).mean()),
        "distance_random": float(np.linalg.norm(random - true[:, None], axis=-1).mean()),
        "latent_norm": float(np.linalg.norm(true, axis=-1).mean()),
    }
    # Recall from the latent associated with the last frame of each episode.
    last = {key: np.stack([p[key][-1] for p in parts]) for key in parts[0]}
    last_query = last if isinstance(episodes[0].observations, dict) else last["obs"]
    assoc_last = associate(model, last_query, n_samples=1, sample=False, seed=seed)
    steps_back = min(max_steps_back, max(r.length for r in episodes) - 1)
    from_true = recall_errors(model, episodes, steps_back)
    associated = [record._replace(latents=record.latents.copy()) for record in episodes]
    for record, z in zip(associated, assoc_last.mean, strict=True):
        record.latents[-1] = z
    from_assoc = recall_errors(model, associated, steps_back)
    out["recall"] = {
        "steps_back": from_true["steps_back"],
        "mse_true_latent": from_true["mse"],
        "mse_associated": from_assoc["mse"],
        "mse_mean_frame": from_true["mse_mean_frame"],
    }
    return out


def write_csv(table: Table, path: str) -> None:
    """Write a table of equal-length columns as CSV."""
    columns = list(table)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        for row in zip(*(table[c] for c in columns), strict=True):
            writer.writerow(row)


def summarize_recall(table: Table, up_to: int = 32) -> dict[str, Any]:
    """Whether recall beats both references at every step back ``<= up_to``, and the worst margins."""
    rows = [i for i, s in enumerate(table["steps_back"]) if s <= up_to]
    beats_mean = all(table["mse"][i] < table["mse_mean_frame"][i] for i in rows)
    beats_current = all(table["mse"][i] < table["mse_current_frame"][i] for i in rows[1:])  # s = 0 is a tie at best
    return {
        "up_to": up_to,
        "beats_mean_frame": beats_mean,
        "beats_current_frame": beats_current,
        "max_ratio_to_mean_frame": max(
            (table["mse"][i] / table["mse_mean_frame"][i] for i in rows), default=float("nan")
        ),
        "max_ratio_to_current_frame": max(
            (table["mse"][i] / max(table["mse_current_frame"][i], 1e-12) for i in rows[1:]), default=float("nan")
        ),
    }
