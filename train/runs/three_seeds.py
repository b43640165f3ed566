#!/usr/bin/env python3
"""Three training seeds of a from-scratch recipe, paired world by world. Standard library only:

    python3 train/runs/three_seeds.py                 # 2026-12-24, the 20 validation worlds
    python3 train/runs/three_seeds.py --test          # 2026-12-24, the 70 test worlds 242-311
    python3 train/runs/three_seeds.py --date 2026-12-20 [--test]
    python3 train/runs/three_seeds.py --date 2026-12-17

The 20 validation worlds are 100-109 and 112-121 (2026-12-17's seed-1 files hold 70 worlds;
these 20 are taken from them). Test files: the bundled models' are models/eval_seeds242-311*.json
(2026-12-20's bundle, flown with the straight-line return measure: train/runs/
2026-12-20_bundled.test*.json), the other seeds' train/runs/DATE_*.test*.json (2026-12-20's
flown with the horizontal return measure of the time). 2026-12-20's validation files are
those of the time (horizontal); its *.ret3d.* files the same models flown again on
2026-12-24 (straight line): --ret3d reads them.

Per group, each seed's mean per drone and episode, then the mean and sd over seeds; per pair
of groups, each seed's paired difference over worlds (+- its standard error), then the mean
and sd of those over seeds."""
import argparse, json, math, os, statistics as st

HERE = os.path.dirname(os.path.abspath(__file__))
MODELS = os.path.join(HERE, "..", "..", "models")
K = ["cumulative reward", "tree drop count", "paying drops", "distance reward", "explored area (km2)", "out of energy", "recharges"]


def runs_2026_12_17():
    R = os.path.join(HERE, "2026-12-17_")
    return list(range(100, 110)) + list(range(112, 122)), {
        "mac on": [R + "mac_0-99_v2_16M.val_comms_on.json", R + "mac_0-99_v2_16M_s2.val20_comms_on.json", R + "mac_0-99_v2_16M_s3.val20_comms_on.json"],
        "mac off": [R + "mac_0-99_v2_16M.val_comms_off.json", R + "mac_0-99_v2_16M_s2.val20_comms_off.json", R + "mac_0-99_v2_16M_s3.val20_comms_off.json"],
        "ma": [R + "ma_0-99_v2_16M.val.json", R + "ma_0-99_v2_16M_s2.val20_comms_off.json", R + "ma_0-99_v2_16M_s3.val20_comms_off.json"],
    }, {}


# The bundled training seed of each 0-99 experiment, by date (their test flights are the
# bundled evaluations of the time), and the stem of the other seeds' files.
BUNDLED = {"2026-12-20": {"mac_0-99": 2, "ma_0-99": 1}, "2026-12-24": {"mac_0-99": 3, "ma_0-99": 2}}
STEM = {"2026-12-20": "{exp}_s{s}", "2026-12-24": "{exp}_boot_s{s}"}


def runs_bundle(date, test, ret3d=False):
    R = os.path.join(HERE, date + "_")
    f = lambda exp, s, what: R + STEM[date].format(exp=exp, s=s) + f".{what}.json"
    val = "ret3d.val20" if ret3d else "val20"
    if not test:
        return list(range(100, 110)) + list(range(112, 122)), {
            "mac on": [f("mac_0-99", s, f"{val}_comms_on") for s in (1, 2, 3)],
            "mac off": [f("mac_0-99", s, f"{val}_comms_off") for s in (1, 2, 3)],
            "ma": [f("ma_0-99", s, f"{val}_comms_off") for s in (1, 2, 3)],
        }, {}
    if date == "2026-12-24":
        on = os.path.join(MODELS, "eval_seeds242-311.json")
        off = os.path.join(MODELS, "eval_seeds242-311_comms_off.json")
    else:
        on, off = R + "bundled.test.json", R + "bundled.test_comms_off.json"
    pick = lambda exp, s, mine, bundled: (bundled, exp) if BUNDLED[date][exp] == s else (f(exp, s, mine), None)
    return list(range(242, 312)), {
        "mac on": [pick("mac_0-99", s, "test", on) for s in (1, 2, 3)],
        "mac off": [pick("mac_0-99", s, "test_comms_off", off) for s in (1, 2, 3)],
        "ma": [pick("ma_0-99", s, "test", on) for s in (1, 2, 3)],
        "scripted": [(on, "scripted")] * 3,
    }, {}


def load(entry, worlds):
    path, model = entry if isinstance(entry, tuple) else (entry, None)
    if not os.path.exists(path):
        return None
    d = json.load(open(path))
    # A file of one policy, or the one named among the policies of a comparison.
    pols = d.get("policies", [d])
    p = next((x for x in pols if model is None or x["model"] == model), None)
    if model is None and len(pols) > 1:
        p = next(x for x in pols if x["model"] not in ("scripted", "random"))
    r = {x["seed"]: x for x in p["per_seed"]}
    return {k: [r[w][k] for w in worlds] for k in K}


def mean(x): return sum(x) / len(x)
def se(d): return math.sqrt(sum((x - mean(d)) ** 2 for x in d) / (len(d) - 1) / len(d))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--date", choices=["2026-12-17", "2026-12-20", "2026-12-24"], default="2026-12-24")
    ap.add_argument("--test", action="store_true", help="the 70 test worlds (2026-12-20, 2026-12-24)")
    ap.add_argument("--ret3d", action="store_true",
                    help="2026-12-20's validation flights of 2026-12-24 (straight-line return)")
    a = ap.parse_args()
    worlds, runs, _ = runs_2026_12_17() if a.date == "2026-12-17" else runs_bundle(a.date, a.test, a.ret3d)
    data = {g: [load(p, worlds) for p in ps] for g, ps in runs.items()}
    for g, ds in data.items():
        for k in K:
            vals = [mean(d[k]) for d in ds if d]
            print(f"{g:8s} {k:22s} per seed " + ", ".join(f"{v:.2f}" for v in vals) + (f"  mean {mean(vals):.2f} sd {st.stdev(vals):.2f}" if len(vals) > 1 else ""))
    pairs = [("mac on", "mac off"), ("mac on", "ma")] + ([("mac on", "scripted"), ("ma", "scripted")] if "scripted" in data else [])
    for x, y in pairs:
        for k in K:
            diffs = []
            for i in range(3):
                if data[x][i] and data[y][i]:
                    d = [p - q for p, q in zip(data[x][i][k], data[y][i][k])]
                    diffs.append((mean(d), se(d)))
            print(f"{x} - {y}: {k:22s} " + ", ".join(f"{m:+.2f} +- {s:.2f}" for m, s in diffs) + (f"  over seeds {mean([m for m, _ in diffs]):+.2f} sd {st.stdev([m for m, _ in diffs]):.2f}" if len(diffs) > 1 else ""))


if __name__ == "__main__":
    main()
