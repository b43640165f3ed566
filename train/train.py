#!/usr/bin/env python3
"""Train one of the paper's experiments and export it as ONNX in the ML-Agents interface.

    python train/train.py --experiment mac_0-99 --out models/mac_0-99.onnx

Experiments (difficulty 5): ma_0 (no communication, seed 0), ma_0-99 (no communication, seeds
0..99 in sequence), mac_0 (communication, seed 0), mac_0-99 (communication, seeds 0..99).
Writes the model, its learning curve (CSV and PNG) and a JSON card beside it.

The defaults are the recipe of the bundled models (train/README.md): PPO from the reward
alone on the paper-v2 observation, the paper's settings but gamma 0.999, a curriculum that
starts the station 30 m from the forest and the terrain at difficulty 1 and moves both to
the paper's world (100 m, difficulty 5) by half the run, potential-based planting shaping 10,
5000-step episodes whose time limit is bootstrapped, 16 worlds of 64 steps a rollout, 1.6e7
agent-steps (10-20 min on 2 cores). The bundle until 2026-12-24 (train/runs/2026-12-20_*):
--curriculum-difficulty 5 --episode-steps 2000 --no-truncation-bootstrap.

The former bundled recipe, a clone of the scripted pilot refined by kickstarted PPO
(train/runs/README.md, 2026-12-15):
--layout paper-v1 --bc-steps 5000 --kickstart 1 --critic-warmup 10 --lr 1e-4 --shaping 0
--curriculum-clearance none --episode-steps 5000 --steps 10000000
The paper's own settings, which never planted here:
--layout paper-v1 --lr 3e-4 --gamma 0.99 --curiosity 0.1 --shaping 0 --curriculum-clearance none
"""

from __future__ import annotations

import argparse
import csv
import json
import pickle
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "python"))

import plot_curve  # noqa: E402
from reforest_train import export, ppo  # noqa: E402

EXPERIMENTS = {
    "ma_0": dict(seeds=[0], communication=False),
    "ma_0-99": dict(seeds=list(range(100)), communication=False),
    "mac_0": dict(seeds=[0], communication=True),
    "mac_0-99": dict(seeds=list(range(100)), communication=True),
}


def clearance(text: str):
    """--curriculum-clearance: metres, or `none` (no curriculum)."""
    return None if text.lower() == "none" else float(text)


def main():
    class Fmt(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
        pass

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=Fmt)
    ap.add_argument("--experiment", choices=sorted(EXPERIMENTS), required=True)
    ap.add_argument("--steps", type=int, default=16_000_000, help="agent-steps to train")
    ap.add_argument("--out", type=Path, required=True, help="the .onnx file to write")
    ap.add_argument("--seed", type=int, default=1, help="training seed (network init, sampling)")
    ap.add_argument("--worlds", type=int, default=16, help="worlds stepped side by side")
    ap.add_argument("--rollout", type=int, default=64,
                    help="steps per agent between updates (buffer = rollout x worlds x 10 drones)")
    ap.add_argument("--minibatch", type=int, default=1024, help="samples per gradient step")
    ap.add_argument("--epochs", type=int, default=3, help="passes over each rollout")
    ap.add_argument("--hidden", type=int, default=128, help="units of each of the 2 trunk layers")
    ap.add_argument("--episode-steps", type=int, default=5000,
                    help="decision steps per training episode (evaluation flies 5000; the "
                         "bundle until 2026-12-24 trained on 2000)")
    ap.add_argument("--bc-steps", type=int, default=0,
                    help="warm start: clone the scripted baseline over this many env steps first "
                         "(0 = from scratch)")
    ap.add_argument("--bc-epochs", type=int, default=8, help="passes over the cloning data")
    ap.add_argument("--kickstart", type=float, default=0.0,
                    help="weight of imitating the scripted teacher on visited states inside the "
                         "PPO loss, fading to --kickstart-floor of it by --kickstart-until "
                         "(Schmitt et al. 2018)")
    ap.add_argument("--kickstart-until", type=float, default=0.25,
                    help="fraction of the run at which the kickstart weight stops fading")
    ap.add_argument("--kickstart-floor", type=float, default=0.6,
                    help="share of the kickstart weight kept after --kickstart-until (0 = none)")
    ap.add_argument("--kickstart-floor-homing", type=float, default=0.0,
                    help="the same share for the continuous actions (forward, yaw, climb) of "
                         "drones that carry no seed: the flight home and the landing")
    ap.add_argument("--kickstart-floor-inbox", type=float, default=None,
                    help="the same share for the continuous actions of drones that carry a seed "
                         "and hear a neighbour's memory: the teacher ignores the inbox (default: "
                         "--kickstart-floor)")
    ap.add_argument("--critic-warmup", type=int, default=0,
                    help="updates that train only the value head first (use with --bc-steps)")
    ap.add_argument("--lr", type=float, default=3e-4, help="Adam step size (the paper's)")
    ap.add_argument("--gamma", type=float, default=0.999,
                    help="discount (the paper's: 0.99, which sees only about 10 s ahead at 10 "
                         "decisions a second)")
    ap.add_argument("--curiosity", type=float, default=0.0,
                    help="strength of the curiosity (RND) reward beside 0.9 extrinsic; 0 = off. "
                         "The paper's 0.1 outweighs the extrinsic reward some twenty times here "
                         "(the RND reward is about 1 a step); 0.01 and 0.002 were tried "
                         "(train/runs/README.md, 2026-12-24 (2))")
    ap.add_argument("--pixel-ramps", action=argparse.BooleanOptionalAction, default=True,
                    help="the fixed per-pixel camera layer before pooling (--no-pixel-ramps pools "
                         "the raw greys, as the first bundled models did)")
    ap.add_argument("--normalize", action=argparse.BooleanOptionalAction, default=False,
                    help="standardise the own vector features by running statistics before the "
                         "trunk (ML-Agents' network_settings.normalize), folded into the exported "
                         "model's first layer")
    ap.add_argument("--layout", choices=["paper-v1", "paper-v2"], default="paper-v2",
                    help="the vector observation: paper-v1 (the inbox's mean, as ML-Agents "
                         "exports) or paper-v2 (each of 3 neighbour messages apart, in the body "
                         "frame, read by a shared encoder and sum pooling; reward alone only)")
    ap.add_argument("--curriculum-clearance", type=clearance, default=30.0, metavar="M",
                    help="curriculum: the station only M m from the forest at the start (a drop "
                         "near the pad pays), rising to the paper's 100 m by --curriculum-until; "
                         "`none`: the paper's world throughout")
    ap.add_argument("--curriculum-difficulty", type=int, default=1, metavar="D",
                    help="curriculum: terrain difficulty D at the start, rising to the "
                         "experiment's (5) by --curriculum-until; 5: none")
    ap.add_argument("--curriculum-service", type=float, default=None, metavar="M",
                    help="curriculum: a seedless drone within 10 m of the pad is serviced up to "
                         "M m above it at the start (the paper's world: 3 m), falling to 3 m by "
                         "--curriculum-until, so that a drone that comes home is serviced "
                         "before it has learnt to descend onto the pad")
    ap.add_argument("--curriculum-service-window", type=float, nargs=2, default=None,
                    metavar=("FROM", "UNTIL"),
                    help="the service curriculum alone runs over these fractions of the run: "
                         "the paper's 3 m before FROM, M at FROM, falling to 3 m by UNTIL "
                         "(default: 0 and --curriculum-until)")
    ap.add_argument("--curriculum-until", type=float, default=0.5,
                    help="fraction of the run at which the curriculum reaches the paper's world")
    ap.add_argument("--shaping", type=float, default=10.0, metavar="K",
                    help="potential-based shaping K (gamma phi(s') - phi(s)) with the planting "
                         "potential phi (1 next to a tree, falling to 0 at 200 m): leaves the "
                         "best policy unchanged (Ng et al. 1999); 0 = off")
    ap.add_argument("--homing", type=float, default=0.0, metavar="H",
                    help="add H times the homing potential to phi (0 with a seed; without one "
                         "1 on the station, falling to 0 at 300 m): points a drone that has "
                         "dropped its seed home for the next; 0 = off (tried at 1 on "
                         "2026-12-22: the policy dropped at once and hovered, train/runs/README.md)")
    ap.add_argument("--homeward", type=float, default=0.0, metavar="W",
                    help="add W times the homeward potential to phi (0 with a seed; without one "
                         "-1 beyond 300 m rising to 0 on the station): a drop is charged by its "
                         "distance from home and flying home gives it back, so nothing gains "
                         "by dropping near the pad; 0 = off (tried at 20 on 2026-12-22: the "
                         "policy dropped at once next to the pad and hovered, "
                         "train/runs/README.md)")
    ap.add_argument("--pad", type=float, default=0.0, metavar="P",
                    help="add P times the pad potential to phi (1 in the station's service zone, "
                         "falling to 0 at 30 m out or 20 m up, with or without a seed): pays the "
                         "descent onto the pad that the return reward (horizontal progress) "
                         "does not; neither a drop nor a service changes it; 0 = off")
    ap.add_argument("--energy", type=float, default=0.0, metavar="E",
                    help="add E times the battery's charge (0 to 1) to phi: flight is charged "
                         "by its drain and a station service paid by the charge it restores, so "
                         "coming home beats running flat; 0 = off (tried at 10 on 2026-12-22: "
                         "the policy stopped flying, train/runs/README.md)")
    ap.add_argument("--truncation-bootstrap", action=argparse.BooleanOptionalAction, default=True,
                    help="a world's episode end is a time limit: bootstrap the critic's value of "
                         "the state each deciding drone was cut off in, instead of taking it as "
                         "the end of everything it could still earn (--no-truncation-bootstrap: "
                         "as every run before 2026-12-24)")
    ap.add_argument("--checkpoint-every", type=int, default=0, metavar="STEPS",
                    help="also export the policy every this many agent-steps, as "
                         "OUT-STEM.STEPS.onnx beside OUT, and the state to go on from, as "
                         "OUT-STEM.resume.pkl (0 = only at the end)")
    ap.add_argument("--resume", type=Path, default=None, metavar="PKL",
                    help="go on from a run's OUT-STEM.resume.pkl (written at each checkpoint and "
                         "at the end) up to --steps: same experiment and settings; the worlds "
                         "start afresh, so it is not bit for bit the run that was not stopped")
    args = ap.parse_args()
    from reforest_train.vec_env import BUILD_PROFILE
    if BUILD_PROFILE != "release":
        print(f"train.py: warning: the Rust binding is a {BUILD_PROFILE} build, so the env steps "
              "two to three times slower; for training, rebuild it: "
              "(cd train && maturin develop --release)", file=sys.stderr)

    cfg = ppo.Config(total_steps=args.steps, seed=args.seed, worlds=args.worlds, rollout=args.rollout,
                     minibatch=args.minibatch, epochs=args.epochs, hidden=args.hidden,
                     episode_steps=args.episode_steps, curiosity=args.curiosity, bc_steps=args.bc_steps,
                     bc_epochs=args.bc_epochs, kickstart=args.kickstart,
                     kickstart_until=args.kickstart_until, kickstart_floor=args.kickstart_floor,
                     kickstart_floor_homing=args.kickstart_floor_homing,
                     kickstart_floor_inbox=args.kickstart_floor_inbox,
                     critic_warmup=args.critic_warmup, lr=args.lr, gamma=args.gamma,
                     pixel_ramps=args.pixel_ramps, layout=args.layout, normalize=args.normalize,
                     curriculum_clearance=args.curriculum_clearance,
                     curriculum_difficulty=args.curriculum_difficulty,
                     curriculum_service=args.curriculum_service,
                     curriculum_service_window=(tuple(args.curriculum_service_window)
                                                if args.curriculum_service_window else None),
                     curriculum_until=args.curriculum_until, shaping=args.shaping,
                     homing=args.homing, energy=args.energy, homeward=args.homeward,
                     pad=args.pad, truncation_bootstrap=args.truncation_bootstrap,
                     **EXPERIMENTS[args.experiment])
    # The code this run trains with, taken before it starts: the trainer and the crates the
    # binding is built from. "-dirty" when those have uncommitted changes (documents aside).
    git = lambda *a: subprocess.run(["git", *a], capture_output=True, text=True,
                                    cwd=Path(__file__).parent).stdout.strip()
    commit = git("rev-parse", "--short", "HEAD")
    if git("status", "--porcelain", "--untracked-files=no", "--", ":/train", ":/sim", ":/agent",
           ":/bridge", ":/Cargo.lock", ":(exclude,glob)**/*.md"):
        commit += "-dirty"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    stem = args.out.with_suffix("")

    command = " ".join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])
    earlier = []  # the invocations a resumed run went on from, oldest first

    def save_state(state):
        tmp = Path(f"{stem}.resume.pkl.tmp")
        tmp.write_bytes(pickle.dumps({"config": asdict(cfg), "state": state,
                                      "commands": earlier + [command]}))
        tmp.replace(f"{stem}.resume.pkl")  # never a half-written file

    def checkpoint(params, steps, state):
        path = f"{stem}.{steps}.onnx"
        export.to_onnx(params, path)
        save_state(state)
        print(f"checkpoint {path} (resume: {stem}.resume.pkl)")

    resume = None
    if args.resume is not None:
        saved = pickle.loads(args.resume.read_bytes())
        mine = {k: v for k, v in asdict(cfg).items() if k != "total_steps"}
        theirs = {k: v for k, v in saved["config"].items() if k != "total_steps"}
        theirs.setdefault("layout", "paper-v1")  # saved before there was a choice
        theirs.setdefault("homing", 0.0)  # saved before the homing potential
        theirs.setdefault("energy", 0.0)  # saved before the energy potential
        theirs.setdefault("homeward", 0.0)  # saved before the homeward potential
        theirs.setdefault("pad", 0.0)  # saved before the pad potential
        theirs.setdefault("normalize", False)  # saved before the normaliser
        theirs.setdefault("curriculum_service", None)  # saved before the service curriculum
        theirs.setdefault("curriculum_service_window", None)
        theirs.setdefault("truncation_bootstrap", False)  # saved before the bootstrap
        if mine != theirs:
            diff = sorted(k for k in mine if mine[k] != theirs.get(k))
            sys.exit(f"train.py: {args.resume} was saved by a run with other settings ({', '.join(diff)})")
        resume = saved["state"]
        earlier = saved.get("commands", [])  # none in a state saved before they were kept
        if resume["steps"] >= cfg.total_steps:
            sys.exit(f"train.py: {args.resume} is at {resume['steps']:,} agent-steps already; "
                     f"ask for more with --steps")
    t0 = time.time()
    params, rows, state = ppo.train(cfg, checkpoint=checkpoint,
                                    checkpoint_every=args.checkpoint_every, resume=resume)
    save_state(state)
    wall = time.time() - t0
    export.to_onnx(params, args.out)
    with open(f"{stem}.curve.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    teacher = plot_curve.teacher_level(cfg.seeds, cfg.communication, cfg.episode_steps)
    plot_curve.plot(rows, f"{stem}.curve.png",
                    f"{args.experiment}: {rows[-1]['agent_steps']:,} agent-steps", teacher)
    card = {
        "experiment": args.experiment,
        "layout": cfg.layout,
        "command": command,
        # Every invocation of a resumed run, oldest first (the last is "command").
        "commands": earlier + [command],
        "agent_steps": rows[-1]["agent_steps"],
        "wall_s": round(wall, 1),
        # This invocation's steps over its wall time (cloning and compilation included).
        "agent_steps_per_s": round((rows[-1]["agent_steps"] - (resume or {"steps": 0})["steps"])
                                   / wall),
        "seeds": f"{cfg.seeds[0]}..{cfg.seeds[-1]}" if len(cfg.seeds) > 1 else str(cfg.seeds[0]),
        "communication": cfg.communication,
        # Who it imitated: the scripted pilot (cloning or kickstarting), or nobody.
        "teacher": "scripted" if cfg.bc_steps > 0 or cfg.kickstart > 0 else None,
        # How `reforest` flies it by default (--stochastic / --deterministic override): a policy
        # learnt from the reward alone is a stochastic one whose rare actions (a drop, about 1
        # step in 100) are never the mode, so its deterministic outputs never plant; a clone
        # learnt the teacher's drops as the mode (its yes-weighted loss).
        "actions": "deterministic" if cfg.bc_steps > 0 or cfg.kickstart > 0 else "sampled",
        "commit": commit,
        "binding": BUILD_PROFILE,  # the Rust module's build: "release" (or a slow "debug")
        "config": {k: v for k, v in asdict(cfg).items() if k != "seeds"},
        "final": rows[-1],
    }
    Path(f"{stem}.card.json").write_text(json.dumps(card, indent=2))
    print(f"wrote {args.out} ({wall:.0f} s, {card['agent_steps_per_s']} agent-steps/s)")


if __name__ == "__main__":
    main()
