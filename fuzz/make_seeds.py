#!/usr/bin/env python3
"""Writes the seed corpora of the fuzz targets (fuzz/README.md) from files in the repository.

fuzz/corpus/bvh_load: small BVH files, each under 4 KiB: the MocapBank fixture cut to a few
frames, and generated files in the dialects the reader accepts (CRLF, lone CR, BOM, tabs after
the header colons, scientific notation, leaf joints without End Site, position channels on any
joint, all six rotation orders).

fuzz/corpus/bundle_load: the real bundle (crates/mib-model/assets/default.mib.safetensors), a
small bundle (tests/golden/lstm.safetensors without its golden.* tensors), a bundle with
metadata and no tensors, and for each small mutations of the header (huge sizes, zero sizes,
wrong dtypes, out-of-range offsets, a huge header length); of the 17 MB real bundle only a few.

Python standard library only; run from anywhere: `python3 fuzz/make_seeds.py`.
"""

import json
import struct
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CORPUS = ROOT / "fuzz" / "corpus"


def bvh_seeds() -> dict[str, bytes]:
    seeds = {}
    mocap = (ROOT / "crates/mib-core/tests/data/test_mocapbank.bvh").read_text()
    head, motion = mocap.split("MOTION", 1)
    lines = motion.splitlines()
    frames = "\n".join(lines[3:5])
    seeds["mocapbank_2_frames.bvh"] = (
        f"{head}MOTION\nFrames:\t2\nFrame Time:\t0.0333333\n{frames}\n"
    )
    plain = (
        "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n"
        "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        "\tJOINT mixamorig7:Spine\n\t{\n\t\tOFFSET 0 10.5 0\n"
        "\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n"
        "\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 5 0\n\t\t}\n\t}\n"
        "\tJOINT L_Wrist_End\n\t{\n\t\tOFFSET 1.2e-05 -3E+02 0\n"
        "\t\tCHANNELS 3 Xrotation Yrotation Zrotation\n\t}\n"
        "\tJOINT Prop\n\t{\n\t\tOFFSET 0 0 0\n\t}\n}\n"
        "MOTION\nFrames: 2\nFrame Time: 0.0083\n"
        "1 2 3 10 20 30 5 6 7 -0 1e-3 4\n\n1.5 2.5 3.5 -170 95 30 -0.5 6 7 0 0 0 \n"
    )
    seeds["plain.bvh"] = plain
    seeds["crlf_bom.bvh"] = "\ufeff" + plain.replace("\n", "\r\n")
    seeds["lone_cr.bvh"] = plain.replace("\n", "\r")
    seeds["tabs_header.bvh"] = plain.replace("Frames: 2", "Frames:\t2").replace(
        "Frame Time: 0.0083", "Frame \t Time:\t0.0083"
    )
    orders = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]
    positions = ["", "Xposition Zposition ", "Yposition ", "", "Zposition Xposition Yposition ", ""]
    text = "HIERARCHY\n"
    values = []
    for i, (o, p) in enumerate(zip(orders, positions)):
        kw = "ROOT" if i == 0 else "JOINT"
        ch = p + " ".join(f"{a}rotation" for a in o)
        n = len(ch.split())
        text += f"{kw} j{i}_{o}\n{{\nOFFSET {i} -{i}.5 0\nCHANNELS {n} {ch}\n"
        values += [str(10 * k + i) for k in range(n)]
    text += "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * len(orders)
    text += f"MOTION\nFrames: 1\nFrame Time: 0.04\n{' '.join(values)}\n"
    seeds["orders.bvh"] = text
    for name, s in seeds.items():
        assert len(s.encode()) < 4096, name
    return {k: v.encode() for k, v in seeds.items()}


def split(b: bytes) -> tuple[dict, bytes]:
    (n,) = struct.unpack("<Q", b[:8])
    return json.loads(b[8 : 8 + n]), b[8 + n :]


def join(header: dict, data: bytes) -> bytes:
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * (-len(h) % 8)
    return struct.pack("<Q", len(h)) + h + data


def without(header: dict, data: bytes, drop) -> tuple[dict, bytes]:
    """The bundle without the tensors `drop(name)` selects, offsets recomputed."""
    out, parts, at = {"__metadata__": header["__metadata__"]}, [], 0
    for name, t in sorted(
        ((k, v) for k, v in header.items() if k != "__metadata__"),
        key=lambda kv: kv[1]["data_offsets"][0],
    ):
        if drop(name):
            continue
        a, b = t["data_offsets"]
        parts.append(data[a:b])
        out[name] = dict(t, data_offsets=[at, at + b - a])
        at += b - a
    return out, b"".join(parts)


def meta_mutations(meta: dict) -> dict[str, dict]:
    """Small, hostile edits of the bundle metadata document."""
    out = {}

    def edit(name, f):
        m = json.loads(json.dumps(meta))
        f(m)
        out[name] = m

    edit("steps_huge", lambda m: m["schedule"].update(steps=10**15))
    edit("steps_u64max", lambda m: m["schedule"].update(steps=2**64 - 1))
    edit("joints_huge", lambda m: m["unet"].update(n_joints=2**62))
    edit("window_huge", lambda m: m["unet"].update(window=2**40))
    edit("window_zero", lambda m: m["unet"].update(window=0))
    edit("channels_huge", lambda m: m["unet"].update(down_channels=[2**40, 2**41, 2**42]))
    edit("time_emb_huge", lambda m: m["unet"].update(time_emb_dim=2**62))
    edit("kernel_huge", lambda m: m["unet"].update(kernel_size=2**63 + 1))
    if m_l := meta.get("lstm"):
        edit("lstm_hidden_huge", lambda m: m["lstm"].update(hidden=2**61))
        edit("lstm_layers_huge", lambda m: m["lstm"].update(num_layers=10**12))
        del m_l
    edit("max_gap_huge", lambda m: m.update(max_gap=2**64 - 1))
    edit("facing_huge", lambda m: m["canonical"].update(facing_frame=2**64 - 1))
    edit("no_skeleton", lambda m: m.pop("skeleton"))
    edit("offsets_nan", lambda m: m["skeleton"].update(offsets=[[1e39, 0, 0]] * len(m["skeleton"]["names"])))
    edit("stats_short", lambda m: m["stats"].update(pos_mean=[0.0]))
    edit("stats_zero_std", lambda m: m["stats"].update(pos_std=[0.0] * len(m["stats"]["pos_std"])))
    edit("axis_zero", lambda m: m["canonical"].update(forward_axis=[0.0, 0.0, 0.0]))
    return out


def bundle_seeds() -> dict[str, bytes]:
    seeds = {}
    real = (ROOT / "crates/mib-model/assets/default.mib.safetensors").read_bytes()
    golden = (ROOT / "tests/golden/lstm.safetensors").read_bytes()
    gh, gd = split(golden)
    gh["__metadata__"] = {"mib_bundle": gh["__metadata__"]["mib_bundle"]}
    small_h, small_d = without(gh, gd, lambda n: n.startswith("golden."))
    empty_h, empty_d = without(small_h, small_d, lambda n: True)
    for base, (h, d) in {
        "real": split(real),
        "small": (small_h, small_d),
        "metadata_only": (empty_h, empty_d),
    }.items():
        seeds[f"{base}.safetensors"] = join(h, d)
        meta = json.loads(h["__metadata__"]["mib_bundle"])
        for name, m in meta_mutations(meta).items():
            hm = dict(h, __metadata__={"mib_bundle": json.dumps(m)})
            seeds[f"{base}_{name}.safetensors"] = join(hm, d)
        tensors = [k for k in h if k != "__metadata__"]
        if not tensors:
            continue
        first = tensors[0]

        def tensor_edit(name, f):
            hm = json.loads(json.dumps(h))
            f(hm[first])
            seeds[f"{base}_{name}.safetensors"] = join(hm, d)

        tensor_edit("dtype_f16", lambda t: t.update(dtype="F16"))
        tensor_edit("dtype_f64", lambda t: t.update(dtype="F64"))
        tensor_edit("shape_overflow", lambda t: t.update(shape=[2**32, 2**32, 2**8]))
        tensor_edit("shape_empty", lambda t: t.update(shape=[0]))
        tensor_edit("offsets_past_end", lambda t: t.update(data_offsets=[0, 2**40]))
        hl = join(h, d)
        seeds[f"{base}_header_len_huge.safetensors"] = struct.pack("<Q", 2**62) + hl[8:]
        seeds[f"{base}_truncated.safetensors"] = hl[: len(hl) // 2]
    # The real bundle is 17 MB: keep a few of its variants, the small bundle has them all.
    keep = {"real", "real_steps_huge", "real_joints_huge", "real_dtype_f16", "real_truncated"}
    return {
        k: v for k, v in seeds.items() if not k.startswith("real") or k.split(".")[0] in keep
    }


def main() -> None:
    for target, seeds in [("bvh_load", bvh_seeds()), ("bundle_load", bundle_seeds())]:
        d = CORPUS / target
        d.mkdir(parents=True, exist_ok=True)
        for name, data in seeds.items():
            (d / name).write_bytes(data)
        print(f"{d}: {len(seeds)} seeds, largest {max(map(len, seeds.values()))} bytes")


if __name__ == "__main__":
    main()
