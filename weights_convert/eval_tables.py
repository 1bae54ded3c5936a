"""eval_tables.py DIR [DIR...]: markdown tables from eval_bundle.sh outputs, one column group per DIR (named by
the folder); foreign clips as window-weighted means per clip family."""
import json, os, sys
from collections import defaultdict
def fam(clip):
    if "/pool/val/" in clip: return "pool val (CMU 3, 9, 13)"
    b = os.path.basename(clip)
    return {"aachan.bvh": "Perfume dance", "cmu_02_01_walk.bvh": "CMU walk", "joe_walk_in_circle.bvh": "Mixamo walk",
            "sfu_0005_Walking001.bvh": "SFU walk", "test_mocapbank.bvh": "MocapBank floor"}.get(b, b)
def short(m):
    # A folder holds one model setting (sampler, gain, samples): its rows are raw or cleaned.
    if not m.startswith("model-"): return m
    return "raw" if m.endswith("-raw") else "cleaned"
dirs = sys.argv[1:]
runs = dirs
for split in ("val", "leftout"):
    print(f"\n### {split} (L2Q / L2P / NPSS)\n")
    rows = {}
    gaps = None
    for r in runs:
        d = json.load(open(f"{r}/{split}.json"))
        for x in d["results"]:
            key = "interp" if x["method"] == "interp" else f"{os.path.basename(r.rstrip('/'))} {short(x['method'])}"
            rows.setdefault(key, {})[x["gap"]] = x
    gaps = sorted({g for v in rows.values() for g in v})
    print("| method | " + " | ".join(f"gap {g}" for g in gaps) + " |")
    print("|---|" + "---|" * len(gaps))
    for k, v in rows.items():
        print(f"| {k} | " + " | ".join(f"{v[g]['l2q']:.4f} / {v[g]['l2p']:.3f} / {v[g]['npss']:.5f}" if g in v else "" for g in gaps) + " |")
print("\n### foreign + pool val (L2Q / L2P / MPJPE/h; window-weighted over the family's clips)\n")
acc = {}
for r in runs:
    d = json.load(open(f"{r}/foreign.json"))
    for c in d["clips"]:
        for x in c["results"]:
            key = (fam(c["clip"]), x["gap_seconds"], "interp" if x["method"] == "interp" else f"{os.path.basename(r.rstrip('/'))} {short(x['method'])}")
            if x["method"] == "interp" and r != runs[0]: continue
            a = acc.setdefault(key, defaultdict(float))
            w = x["windows"]
            for m in ("l2q", "l2p", "mpjpe", "boundary_pop"): a[m] += w * x[m]
            a["w"] += w
fams = sorted({k[0] for k in acc})
meths = ["interp"] + [f"{os.path.basename(r.rstrip('/'))} {m}" for r in runs for m in ("raw", "cleaned")]
print("| family | gap s | " + " | ".join(meths) + " |")
print("|---|---|" + "---|" * len(meths))
for f in fams:
    for g in (0.5, 1.0):
        cells = []
        for m in meths:
            a = acc.get((f, g, m))
            cells.append(f"{a['l2q']/a['w']:.3f} / {a['l2p']/a['w']:.2f} / {a['mpjpe']/a['w']:.4f}" if a and a["w"] else "")
        print(f"| {f} | {g} | " + " | ".join(cells) + " |")
