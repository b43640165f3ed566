#!/usr/bin/env python3
"""Draws a learning curve (train.py's CSV) as a PNG: the raw per-update values, a rolling
mean, where the kickstart weights stopped fading, and the scripted baseline's level in the
same env.

    python train/plot_curve.py models/mac_0-99.curve.csv   # writes models/mac_0-99.curve.png
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "python"))


def teacher_level(seeds, communication, episode_steps=5000, steps=5000, worlds=10):
    """The scripted baseline's reward per agent-step and drops per 1000 agent-steps in the
    training env (same seeds, flight path, episode length)."""
    import numpy as np
    from reforest_train.vec_env import VecEnv
    env = VecEnv(seeds=seeds, worlds=worlds, drones=10, communication=communication,
                 episode_steps=episode_steps)
    env.reset()
    total = 0.0
    for _ in range(steps):
        c, d = env.scripted_actions()
        _, _, reward, _, _ = env.step(c, d)
        total += float(reward.sum())
    n = steps * env.num_agents
    return total / n, 1000.0 * env.drops_total() / n


def fade_end(x, weight):
    """The first step at which a fading weight reaches its final value; None if it never faded
    (or the column is missing)."""
    if not weight or max(weight) <= weight[-1]:
        return None
    return next(xi for xi, k in zip(x, weight) if k == weight[-1] and xi > x[0])


def plot(rows, png, title, teacher=None, window=25):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    x = np.array([float(r["agent_steps"]) for r in rows])
    # Where each kickstart weight stops fading (the way home has its own floor): one marker
    # per distinct point, or one for both where they end together.
    ends = {}
    for key, what in (("kickstart", "kickstart fade ends"),
                      ("kickstart_homing", "homing kickstart fade ends")):
        end = fade_end(x, [float(r.get(key, 0) or 0) for r in rows])
        if end is not None and end not in ends:
            ends[end] = what
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    for a, key, label, ref in ((ax[0], "reward_per_step", "mean reward per agent-step", 0),
                               (ax[1], "drops_per_1000", "seed drops per 1000 agent-steps", 1)):
        y = np.array([float(r[key]) for r in rows])
        a.plot(x, y, color="tab:blue", alpha=0.25, lw=0.8, label="per update")
        if len(y) >= window:
            smooth = np.convolve(y, np.ones(window) / window, mode="valid")
            a.plot(x[window - 1:], smooth, color="tab:blue", lw=2, label=f"mean of {window} updates")
        if teacher is not None:
            a.axhline(teacher[ref], color="tab:green", ls="--", lw=1.5, label="scripted baseline")
        for end, what, ls in zip(ends, ends.values(), (":", "-.")):
            a.axvline(end, color="tab:gray", ls=ls, lw=1.5, label=what)
        a.set_title(label)
        a.set_xlabel("agent-steps")
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8, loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("csv", type=Path, nargs="+", help="curve CSVs written by train.py")
    ap.add_argument("--no-teacher", action="store_true", help="skip the scripted baseline's line")
    args = ap.parse_args()
    for path in args.csv:
        rows = list(csv.DictReader(open(path)))
        stem = str(path).removesuffix(".curve.csv")
        card_path = Path(f"{stem}.card.json")
        card = json.loads(card_path.read_text()) if card_path.is_file() else {}
        teacher = None
        if card and not args.no_teacher:
            lo, _, hi = card["seeds"].partition("..")
            seeds = list(range(int(lo), int(hi or lo) + 1))
            teacher = teacher_level(seeds, card["communication"],
                                    card.get("config", {}).get("episode_steps", 5000))
        title = f"{card.get('experiment', Path(stem).name)}: {int(float(rows[-1]['agent_steps'])):,} agent-steps"
        png = f"{stem}.curve.png"
        plot(rows, png, title, teacher)
        print(f"wrote {png}" + (f" (teacher {teacher[0]:.4f} reward/step)" if teacher else ""))


if __name__ == "__main__":
    main()
