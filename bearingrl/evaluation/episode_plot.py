"""Episode figures: progression snapshots (like the seed's figures 1 and 3) and animated GIFs.

An *episode* is a dict with ``"config"`` (``EnvConfig``) and ``"frames"``: one per state
(reset, then after every step), each ``{"particles": [N, 4], "seeker": [3], "target": [4]}``
as numpy arrays (``bearingrl.evaluation.evaluator.record_episode`` makes one); optional
``"label"`` (the policy), ``"episode_label"`` (which episode: its seed) and
``"tracking_error"`` (m, one per step). Axes are east
(x) and north (y) in metres, so north is up as on a map. Colours are Okabe-Ito (colour-blind
safe), and seeker and target also differ by marker and line style.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bearingrl.files import atomic_write

# Okabe-Ito, colour-blind safe.
COLOURS = {"seeker": "#0072B2", "target": "#D55E00", "particles": "#009E73", "estimate": "#CC79A7"}


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (figures are only written to files)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def record_random_episode(seed: int = 0, steps: int = 100, config=None) -> dict[str, Any]:
    """One episode of the random policy (kept for callers of the first demo)."""
    from bearingrl.evaluation.evaluator import record_episode

    return record_episode("random", config, seed=seed, steps=steps)


def default_times(episode: dict[str, Any]) -> list[int]:
    """Four time points: the start, one and two thirds, the end."""
    last = len(episode["frames"]) - 1
    return sorted({0, last // 3, 2 * last // 3, last})


def tracks(episode: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The seeker's and the target's positions ``[T + 1, 2]`` (east, north) over the episode."""
    frames = episode["frames"]
    return (
        np.stack([f["seeker"][:2] for f in frames])[:, ::-1],
        np.stack([f["target"][:2] for f in frames])[:, ::-1],
    )


def _snapshot(episode: dict[str, Any], t: int, paths: tuple[np.ndarray, np.ndarray]) -> dict[str, np.ndarray]:
    """What the map shows at state ``t``, each as (east, north) points: the particles, both
    tracks up to ``t``, the seeker, the target and the estimate ``E[b]``."""
    f = episode["frames"][t]
    return {
        "particles": f["particles"][:, [1, 0]],
        "seeker_track": paths[0][: t + 1],
        "target_track": paths[1][: t + 1],
        "seeker": f["seeker"][[1, 0]],
        "target": f["target"][[1, 0]],
        "estimate": f["particles"][:, :2].mean(0)[::-1],
    }


def move_snapshot(artists: dict[str, Any], episode: dict[str, Any], t: int, paths=None) -> None:
    """Move the artists ``draw_snapshot`` made to state ``t`` (``paths``: ``tracks(episode)``,
    computed once by a caller that moves them often)."""
    v = _snapshot(episode, t, paths if paths is not None else tracks(episode))
    artists["particles"].set_offsets(v["particles"])
    for name in ("seeker_track", "target_track"):
        artists[name].set_data(*v[name].T)
    for name in ("seeker", "target", "estimate"):
        artists[name].set_data([v[name][0]], [v[name][1]])
    artists["safe_distance"].center = tuple(v["seeker"])


def draw_snapshot(ax, episode: dict[str, Any], t: int, legend: bool = False) -> dict[str, Any]:
    """Particles at state ``t``, the seeker and target tracks up to it, the estimate, and the
    safe-distance circle around the seeker (every one labelled for a legend; ``legend=True``
    draws one inside the axes). Returns the artists by name (``move_snapshot`` moves them)."""
    plt = pyplot()
    cfg = episode["config"]
    v = _snapshot(episode, t, tracks(episode))
    artists = {
        "particles": ax.scatter(
            *v["particles"].T, s=1, alpha=0.3, color=COLOURS["particles"], label="particles", rasterized=True
        ),
        "seeker_track": ax.plot(*v["seeker_track"].T, color=COLOURS["seeker"], lw=1.5, label="seeker")[0],
        "target_track": ax.plot(*v["target_track"].T, color=COLOURS["target"], lw=1.5, ls="--", label="target")[0],
        "seeker": ax.plot(*v["seeker"], "o", color=COLOURS["seeker"])[0],
        "target": ax.plot(*v["target"], "*", color=COLOURS["target"], ms=10)[0],
        "estimate": ax.plot(*v["estimate"], "x", color=COLOURS["estimate"], ms=8, mew=2, label=r"estimate $E[b]$")[0],
    }
    artists["safe_distance"] = plt.Circle(
        tuple(v["seeker"]),
        cfg.safe_distance_m,
        fill=False,
        color=COLOURS["seeker"],
        ls=":",
        label=f"safe distance d = {cfg.safe_distance_m:g} m",
    )
    ax.add_patch(artists["safe_distance"])
    ax.set_xlim(0, cfg.domain_size_m)
    ax.set_ylim(0, cfg.domain_size_m)
    ax.set_aspect("equal")
    ax.set_title(f"step {t}")
    if legend:
        ax.legend(loc="upper left", fontsize=7)
    return artists


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` atomically (the format from the suffix) and close it."""
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, bbox_inches="tight"))  # legends outside stay
    finally:
        pyplot().close(fig)


def plot_episode_snapshots(episode: dict[str, Any], path: str | Path, times: list[int] | None = None) -> Path:
    """One row of panels at ``times`` (default: 4 time points)."""
    return plot_progressions([episode], path, times)


def progression_layout(n_episodes: int, n_times: int, max_panels: int = 16, max_cols: int = 4) -> tuple[int, int]:
    """``(times_per_episode, episodes_per_row)`` for ``plot_progressions``: every time point of
    every episode while that fits in ``max_panels`` panels (one row per episode); otherwise
    fewer, later time points per episode (at least the last one), with several episodes side
    by side in rows of at most ``max(max_cols, times_per_episode)`` panels, so the figure
    stays near ``max_panels`` panels whatever the number of policies."""
    if n_episodes < 1 or n_times < 1:
        raise ValueError(
            f"plot_progressions needs at least one episode and one time point, got {n_episodes}, {n_times}"
        )
    if n_episodes * n_times <= max_panels:
        return n_times, 1
    k = max(1, min(n_times, max_panels // n_episodes))
    return k, max(1, max_cols // k)


def plot_progressions(
    episodes: list[dict[str, Any]], path: str | Path, times: list[int] | None = None, max_panels: int = 16
) -> Path:
    """Snapshots of episodes (e.g. one per policy, same episode) at time points (default: 4).
    Up to ``max_panels`` panels: one row per episode, one column per time point, each row
    named by its policy and episode. With more episodes than that holds, each gets its last
    ``max_panels // len(episodes)`` time points (at least the end) and the episodes sit side by
    side, each panel titled with its policy (``progression_layout``). One legend above."""
    plt = pyplot()
    times = times or default_times(episodes[0])
    k, per_row = progression_layout(len(episodes), len(times), max_panels)
    times = times[len(times) - k :]
    rows, cols = -(-len(episodes) // per_row), per_row * k
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.8 * rows + 0.6), squeeze=False)
    for i, episode in enumerate(episodes):
        r, c0 = divmod(i, per_row)
        label = "\n".join(x for x in (episode.get("label"), episode.get("episode_label")) if x)
        for j, t in enumerate(times):
            ax = axes[r][c0 * k + j]
            step = min(t, len(episode["frames"]) - 1)
            draw_snapshot(ax, episode, step)
            if per_row == 1 or i + per_row >= len(episodes):  # side by side: the lowest panels only
                ax.set_xlabel("east (m)")
            if per_row > 1 and label:
                ax.set_title(f"{label}, step {step}", fontsize=9)
        if per_row == 1:
            axes[r][0].set_ylabel(f"{label}\nnorth (m)" if label else "north (m)")
        elif c0 == 0:
            axes[r][0].set_ylabel("north (m)")
    for ax in axes.flat[len(episodes) * k :]:
        ax.set_visible(False)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), fontsize=9, markerscale=2, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.5 / fig.get_figheight()))
    return save_figure(fig, path)


def render_gif(
    episode: dict[str, Any], path: str | Path, fps: int = 8, every: int = 1, dpi: int = 80, progress: bool = False
) -> Path:
    """An animated GIF of the episode (Pillow; no ffmpeg needed); with ``progress``, a tqdm bar
    over the frames drawn (on stderr).

    The map is what ``draw_snapshot`` draws. The still parts (axes, ticks, labels, legend) are
    drawn once; each frame restores them and draws only what moves (particles, tracks, markers,
    the safe-distance circle, the title) before its pixels are taken."""
    plt = pyplot()
    from PIL import Image

    frames = list(range(0, len(episode["frames"]), max(1, every)))
    if frames[-1] != len(episode["frames"]) - 1:
        frames.append(len(episode["frames"]) - 1)
    fig, ax = plt.subplots(figsize=(5.4, 6.1), dpi=dpi)
    fig.subplots_adjust(left=0.14, right=0.96, top=0.88, bottom=0.2)
    label = episode.get("label", "")
    which = episode.get("episode_label", "")
    errors = episode.get("tracking_error")
    title = ", ".join(x for x in (label, which) if x)
    artists = draw_snapshot(ax, episode, frames[0])  # the artists of the first frame, moved below
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    # below the map, so it never hides the tracks
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, fontsize=8, markerscale=2, frameon=False)
    moving = [*sorted(artists.values(), key=lambda a: a.get_zorder()), ax.title]  # matplotlib's order
    for artist in moving:
        artist.set_animated(True)
    canvas = fig.canvas
    canvas.draw()
    still = canvas.copy_from_bbox(fig.bbox)
    paths = tracks(episode)  # once: each frame shows a prefix of them
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(frames), desc=f"render {label}".strip(), unit="frame", leave=False)
    images = []
    try:
        for t in frames:
            move_snapshot(artists, episode, t, paths)
            line = f"step {t}" + (f", error {errors[t - 1]:.1f} m" if errors and t > 0 else "")
            ax.set_title(f"{title}\n{line}" if title else line, fontsize=12)
            canvas.restore_region(still)
            for artist in moving:
                ax.draw_artist(artist)
            rgb = np.asarray(canvas.buffer_rgba())[..., :3]
            image = Image.fromarray(rgb.copy())
            images.append(image)  # Pillow gives each frame its own palette when it writes the GIF
            if bar is not None:
                bar.update(1)
        duration = max(10, round(1000 / fps))  # ms per frame (a GIF counts in hundredths of a second)

        def save(tmp: Path) -> None:
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0)

        return atomic_write(path, save)
    finally:
        if bar is not None:
            bar.close()
        plt.close(fig)


__all__ = [
    "COLOURS",
    "move_snapshot",
    "tracks",
    "default_times",
    "draw_snapshot",
    "plot_episode_snapshots",
    "plot_progressions",
    "progression_layout",
    "pyplot",
    "record_random_episode",
    "render_gif",
    "save_figure",
]
