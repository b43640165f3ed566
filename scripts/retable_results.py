"""Rewrites the evaluation tables of README.md and docs/results.md from models/eval_*.json,
keeping every cell's shown decimals: the rules tests/docs.rs checks the tables by (which file a
table quotes from its first header cell, which policy from a row or column label, which metric
from the other). Standard-library Python; `scripts/regenerate-results` runs it after the evals.

Usage: retable_results.py [ROOT]   (the repository root, `.` by default)
"""
import json
import re
import sys

ROOT = sys.argv[1] if len(sys.argv) > 1 else "."
POLICY = {"scripted baseline": "scripted", "random": "random", "MA 0": "ma_0", "MA 0-99": "ma_0-99",
          "MAC 0": "mac_0", "MAC 0-99": "mac_0-99"}
METRIC = {"distance reward": "distance reward", "tree drop count": "tree drop count",
          "cumulative reward": "cumulative reward", "tree-drop reward": "tree drop reward",
          "paying drops": "paying drops", "out of energy": "out of energy", "recharges": "recharges",
          "crashes": "crashes", "mean drop distance to a tree (m)": "mean drop distance to tree (m)",
          "drops inside 2.5-75 m": "drops inside 2.5-75 m (share)",
          "explored area (km²)": "explored area (km2)",
          "explored share of the map": "explored area (share of map)"}
PAIRED = "cumulative reward, paired with the baseline"
cache = {}
def policy(file, model):
    if file not in cache:
        cache[file] = json.load(open(f"{ROOT}/models/{file}"))
    for p in cache[file]["policies"]:
        if p["model"] == model:
            return p
    raise SystemExit(f"{file} has no {model}")
def eval_file(h):
    if h in ("experiment", "seed 111"):
        return "eval_seed111.json"
    if "seeds " not in h:
        return None
    rng = re.split(r"[\s,]", h.split("seeds ")[1])[0]
    return f"eval_seeds{rng}{'_comms_off' if 'radio off' in h else ''}.json"
def fmt(shown, value):
    d = len(shown.split(".")[1]) if "." in shown else 0
    out = f"{value:.{d}f}"
    if out.startswith("-") and float(out) == 0.0:
        out = out[1:]
    if shown.startswith("+") and not out.startswith("-"):
        out = "+" + out
    return out
def cell_of(cell, p, label):
    if not cell or label.startswith("paper:"):
        return cell
    better = None
    if " (" in cell:
        cell, better = cell.split(" (", 1)
    mean, spread = (cell.split(" ± ") + [None])[:2]
    if label == PAIRED:
        q = p["vs_baseline"]["paired_over_seeds"]["cumulative reward"]
        return f"{fmt(mean, q['mean'])} ± {fmt(spread, q['se'])} ({int(q['seeds_better'])} of {int(q['seeds'])})"
    m = p["per_episode"][METRIC[label]]
    s = fmt(mean, m["mean"])
    if spread is not None:
        s += f" ± {fmt(spread, m['std'])}"
    return s
def cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]
def join(old, new):
    segs = old.strip().strip("|").split("|")
    out = [seg if not seg.strip() else f" {c} " for seg, c in zip(segs, new)]
    return "|" + "|".join(out) + "|"
def rewrite(path):
    lines = open(path).read().split("\n")
    i, in_code = 0, False
    while i < len(lines):
        if lines[i].startswith("```"):
            in_code = not in_code
        if in_code or not lines[i].startswith("|"):
            i += 1
            continue
        header = cells(lines[i]); j = i + 1
        rows = []
        while j < len(lines) and lines[j].startswith("|"):
            rows.append(j); j += 1
        f = eval_file(header[0])
        if f:
            by_cols = all(h in POLICY for h in header[1:])
            for r in rows:
                if lines[r].startswith("|---"):
                    continue
                row = cells(lines[r])
                new = [row[0]]
                for k, c in enumerate(row[1:], 1):
                    model, label = (POLICY[header[k]], row[0]) if by_cols else (POLICY[row[0]], header[k])
                    new.append(cell_of(c, policy(f, model), label))
                lines[r] = join(lines[r], new)
        elif header[0].startswith("run ("):
            for r in rows:
                row = cells(lines[r])
                if lines[r].startswith("|---"):
                    continue
                if row[0] == "scripted baseline":
                    model = "scripted"
                elif "(bundled)" in row[0]:
                    model = row[0].split("`")[1].split(" ")[0]
                else:
                    continue
                mean = policy("eval_seeds242-311.json", model)["per_episode"]["cumulative reward"]["mean"]
                row[-1] = fmt(row[-1], mean)
                lines[r] = join(lines[r], row)
        i = j
    open(path, "w").write("\n".join(lines))
for page in ("README.md", "docs/results.md"):
    rewrite(f"{ROOT}/{page}")
