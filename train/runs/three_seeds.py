#!/usr/bin/env python3
"""The three training seeds of 2026-12-17 (4), paired on the 20 validation worlds 100-109 and
112-121 (the seed-1 files hold 70 worlds; these 20 are taken from them). Standard library only:

    python3 train/runs/three_seeds.py

Per group, each seed's mean per drone and episode, then the mean and sd over seeds; per pair
of groups, each seed's paired difference over worlds (+- its standard error), then the mean
and sd of those over seeds."""
import json, math, os, statistics as st
W = list(range(100, 110)) + list(range(112, 122))
K = ["cumulative reward", "tree drop count", "paying drops", "distance reward", "explored area (km2)", "out of energy", "recharges"]
def load(p):
    d = json.load(open(p)); r = {x["seed"]: x for x in d["per_seed"]}
    return {k: [r[w][k] for w in W] for k in K}
R = os.path.join(os.path.dirname(os.path.abspath(__file__)), "2026-12-17_")
runs = {
  "mac on": [R + "mac_0-99_v2_16M.val_comms_on.json", R + "mac_0-99_v2_16M_s2.val20_comms_on.json", R + "mac_0-99_v2_16M_s3.val20_comms_on.json"],
  "mac off": [R + "mac_0-99_v2_16M.val_comms_off.json", R + "mac_0-99_v2_16M_s2.val20_comms_off.json", R + "mac_0-99_v2_16M_s3.val20_comms_off.json"],
  "ma": [R + "ma_0-99_v2_16M.val.json", R + "ma_0-99_v2_16M_s2.val20_comms_off.json", R + "ma_0-99_v2_16M_s3.val20_comms_off.json"],
}
data = {g: [load(p) if os.path.exists(p) else None for p in ps] for g, ps in runs.items()}
def mean(x): return sum(x) / len(x)
def se(d): return math.sqrt(sum((x - mean(d)) ** 2 for x in d) / (len(d) - 1) / len(d))
for g, ds in data.items():
    for k in K:
        vals = [mean(d[k]) for d in ds if d]
        print(f"{g:8s} {k:22s} per seed " + ", ".join(f"{v:.2f}" for v in vals) + (f"  mean {mean(vals):.2f} sd {st.stdev(vals):.2f}" if len(vals) > 1 else ""))
for a, b in [("mac on", "mac off"), ("mac on", "ma")]:
    for k in K:
        diffs = []
        for i in range(3):
            if data[a][i] and data[b][i]:
                d = [x - y for x, y in zip(data[a][i][k], data[b][i][k])]
                diffs.append((mean(d), se(d)))
        print(f"{a} - {b}: {k:22s} " + ", ".join(f"{m:+.2f} +- {s:.2f}" for m, s in diffs) + (f"  over seeds {mean([m for m,_ in diffs]):+.2f} sd {st.stdev([m for m,_ in diffs]):.2f}" if len(diffs) > 1 else ""))
