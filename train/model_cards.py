#!/usr/bin/env python3
"""Writes models/README.md, the model cards, from the cards train.py leaves beside each
bundled policy (models/NAME.card.json). Standard library only.

    python3 train/model_cards.py            # rewrite models/README.md
    python3 train/model_cards.py --check    # exit 1 if models/README.md is out of date
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

MODELS = Path(__file__).resolve().parent.parent / "models"
ORDER = ["ma_0", "ma_0-99", "mac_0", "mac_0-99"]
WHAT = {
    "ma_0": "no communication, trained on seed 0 only",
    "ma_0-99": "no communication, trained on seeds 0..99 in sequence",
    "mac_0": "communication (the neighbours' memories in the observation), seed 0 only",
    "mac_0-99": "communication, seeds 0..99 in sequence; the default policy of every command",
}

# How each bundled run was picked among the runs of its experiment (train/runs/README.md).
CHOSEN = {
    "ma_0": "not chosen: the command of `ma_0-99` with the experiment changed",
    "ma_0-99": "the best of three training seeds (1-3) by cumulative reward on the 20 "
               "validation worlds 100-109 and 112-121 (sampled, one episode a world)",
    "mac_0": "not chosen: the command of `mac_0-99` with the experiment changed",
    "mac_0-99": "the best of three training seeds (1-3) by cumulative reward on the 20 "
                "validation worlds 100-109 and 112-121, radio on (sampled, one episode a world)",
}

HEAD = """# Bundled policies

The paper's four experiments at difficulty 5, trained by PPO from the reward alone (no
imitation of the scripted pilot: every card says `"teacher": null`) on the Rust world,
through the flight path SITL flies, and exported in Unity ML-Agents' ONNX interface
(DESIGN.md section 5; `agent/src/mlagents.rs` lists every tensor). Every command takes them
by name: `--model mac_0-99` (the default), `mac_0`, `ma_0-99`, `ma_0`. They read the
`paper-v2` observation (each neighbour's message apart) and are flown with their sampled
actions (their card says `"actions": "sampled"`; `--deterministic` takes the mean and the
mode, which never drops a seed). `reforest eval --compare` puts all four beside the scripted
baseline and the random policy; the README has that table beside the paper's.

The former bundled models are kept in `train/runs/`: the clones of the scripted pilot refined
by kickstarted PPO (scoring above the pilot), as ablations, `2026-12-15_NAME_cloned.onnx`
(fly one with `--model train/runs/2026-12-15_mac_0-99_cloned.onnx`), and the first bundle
learnt from the reward alone (2026-12-20 to 2026-12-24: 2000-step training episodes, no
difficulty curriculum), `2026-12-20_{mac_0-99_s2,ma_0-99_s1,mac_0_s2,ma_0_s1}.onnx`.

This file is written by `python3 train/model_cards.py` from the `NAME.card.json` files that
`train/train.py` leaves beside each model; the tests check every card and model here.

The scores under each card come from `eval_seed111.json` (`reforest eval --compare --json`:
10 runs x 1e6 agent-steps on the unseen seed 111, the paper's protocol),
`eval_seeds100-109.json` and `eval_seeds112-141.json` (`reforest eval --compare --seed
100-109 --steps 5000 --runs 1 --json`: one episode on each world; 100-109 and 112-121 are
the validation worlds the runs were chosen on) and `eval_seeds242-311.json` (the test:
seventy worlds first flown after the choice). Per drone and 5000-step episode; the metrics
are defined in docs/results.md.

Check a file with `cargo run --release -- model inspect models/FILE.onnx`.
`cargo run --release -- model reference --out out/reference.onnx` writes a random-weight
model of the heavier reference architecture that `reforest bench policy` times.
"""


# `reforest eval --compare --json` results kept beside the models (see the README).
EVALS = [("eval_seed111.json", "unseen seed 111 (the paper's test)"),
         ("eval_seeds100-109.json", "unseen seeds 100-109 (validation)"),
         ("eval_seeds112-141.json", "unseen seeds 112-141 (112-121: validation)"),
         ("eval_seeds242-311.json", "unseen seeds 242-311 (test, after the choice)"),
         ("eval_seeds242-311_comms_off.json", "the same test worlds, radio off")]


def eval_rows(name: str) -> list[str]:
    rows = []
    for file, what in EVALS:
        path = MODELS / file
        if not path.is_file():
            continue
        for p in json.loads(path.read_text())["policies"]:
            if Path(p["model"]).stem != name and p["model"] != name:
                continue
            m = p["per_episode"]
            f = lambda k: f"{m[k]['mean']:.1f}" if m[k]["mean"] is not None else "n/a"
            rows.append(f"| {what} | cumulative reward {f('cumulative reward')}, tree drops "
                        f"{f('tree drop count')} ({f('paying drops')} paying), distance reward "
                        f"{f('distance reward')} per drone and episode |")
    return rows


def card_md(name: str, card: dict) -> str:
    cfg = card.get("config", {})
    wall = card["wall_s"]
    lines = [
        f"## `{name}.onnx`: {WHAT.get(name, '')}",
        "",
        f"![learning curve]({name}.curve.png)",
        "",
        "| | |",
        "|---|---|",
        f"| observation layout | `{card['layout']}` ({VECTOR.get(card['layout'], '?')}-vector + 16 x 16 camera) |",
        f"| training command | {commands(card)} |",
        f"| agent-steps | {card['agent_steps']:,} |",
        f"| wall time | {wall:.0f} s ({wall / 60:.1f} min), {card['agent_steps_per_s']:,} agent-steps/s, 2-core CPU |",
        f"| seeds | {card['seeds']} (difficulty {cfg.get('difficulty', 5)}) |",
        f"| communication | {'on' if card['communication'] else 'off'} |",
        f"| training seed | {cfg.get('seed')}; {CHOSEN.get(name, 'not chosen')} |",
        f"| commit | `{card['commit']}` |",
        f"| recipe | {recipe(cfg)} |",
        f"| flown | {card.get('actions', 'deterministic')} actions by default |",
        f"| network | {camera_encoder(cfg)} -> dense 64; with the {vector_encoder(card['layout'])} -> 2 x {cfg.get('hidden')} ReLU; "
        f"Gaussian (3) and two categorical (2 + 2) heads |",
        f"| files | `{name}.onnx`, `{name}.card.json`, `{name}.curve.csv`, `{name}.curve.png` |",
    ] + eval_rows(name) + [""]
    return "\n".join(lines)


VECTOR = {"paper-v1": 30, "paper-v2": 48}


def commands(card) -> str:
    """The command, or every invocation of a resumed run (cards written before train.py kept
    them record the last; the bundled runs of 2026-12-20 first ran it with `--steps 8000000`
    and without `--resume`)."""
    runs = card.get("commands") or [card["command"]]
    if len(runs) == 1 and "--resume" in runs[0]:
        return (f"`{runs[0]}`, resumed from the same command with `--steps 8000000` and "
                f"without `--resume`")
    return ", then ".join(f"`{c}`" for c in runs)


def recipe(cfg) -> str:
    """The training recipe, from the card's config: PPO's settings, and what else shaped it."""
    ppo = (f"PPO (lr {cfg.get('lr')}, gamma {cfg.get('gamma')}, lambda {cfg.get('lam')}, clip "
           f"{cfg.get('clip')}, entropy {cfg.get('entropy')}, buffer "
           f"{cfg.get('rollout', 0) * cfg.get('worlds', 0) * cfg.get('drones', 0)} = "
           f"{cfg.get('worlds')} worlds x {cfg.get('drones')} drones x {cfg.get('rollout')} steps, "
           f"minibatch {cfg.get('minibatch')}, {cfg.get('epochs')} epochs, "
           f"{cfg.get('episode_steps')}-step episodes)")
    if cfg.get("bc_steps", 0) or cfg.get("kickstart", 0):
        return (f"behaviour cloning of the scripted baseline ({cfg.get('bc_steps', 0)} env "
                f"steps, {cfg.get('bc_epochs', 0)} epochs), {cfg.get('critic_warmup', 0)} "
                f"critic-only updates, then {ppo} with a kickstarting weight of "
                f"{cfg.get('kickstart')} fading to {cfg.get('kickstart_floor', 0.0):.0%} of it "
                f"by {cfg.get('kickstart_until', 0):.0%} of the run")
    extras = []
    if cfg.get("curriculum_clearance") is not None:
        extras.append(f"a curriculum: the station {cfg['curriculum_clearance']:g} m from the "
                      f"forest at the start, 100 m (the paper's) from "
                      f"{cfg.get('curriculum_until', 0.5):.0%} of the run")
    if cfg.get("curriculum_difficulty") is not None:
        extras.append(f"terrain difficulty {cfg['curriculum_difficulty']} rising to "
                      f"{cfg.get('difficulty')}")
    if cfg.get("shaping", 0):
        extras.append(f"potential-based planting shaping K = {cfg['shaping']:g}")
        for k, what in (("homing", "homing"), ("energy", "energy (battery charge)"),
                        ("homeward", "homeward")):
            if cfg.get(k, 0):
                extras.append(f"plus {cfg[k]:g} x the {what} potential")
    if cfg.get("curiosity", 0):
        extras.append(f"curiosity (RND) {cfg['curiosity']:g}")
    if cfg.get("truncation_bootstrap", False):
        extras.append("the value bootstrapped where an episode's time limit cut a drone off")
    tail = f"; {', '.join(extras)}" if extras else ""
    return f"{ppo} from the reward alone (no cloning, no kickstarting){tail}"


def vector_encoder(layout) -> str:
    """What the trunk reads of the vector under the card's layout."""
    if layout == "paper-v2":
        return ("own features, and each neighbour message through one shared encoder (dense "
                "4 -> 16, ReLU) summed over the slots")
    return "vector"


def camera_encoder(cfg) -> str:
    """The camera's path into the trunk, from the card's config (cards written before the
    per-pixel layer existed have no `pixel_ramps`: they had none)."""
    if cfg.get("pixel_ramps", False):
        return ("camera -> fixed per-pixel ramps (1 x 1 convolution to 6 channels, ReLU) "
                "-> 2 x 2 average pool")
    return "camera 2 x 2 average pool"


def render() -> str:
    parts = [HEAD]
    for name in ORDER:
        path = MODELS / f"{name}.card.json"
        if not path.is_file():
            parts.append(f"## `{name}.onnx`\n\nNot trained yet.\n")
            continue
        parts.append(card_md(name, json.loads(path.read_text())))
    return "\n".join(parts)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="exit 1 if models/README.md is out of date")
    args = ap.parse_args()
    text = render()
    out = MODELS / "README.md"
    if args.check:
        if not out.is_file() or out.read_text() != text:
            print(f"{out} is out of date: run python3 train/model_cards.py", file=sys.stderr)
            sys.exit(1)
        return
    out.write_text(text)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
