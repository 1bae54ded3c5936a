"""Reading and writing mib model bundles (``*.mib.safetensors``, FORMATS.md §2).

A bundle holds the UNet's tensors under ``unet.`` and the LSTM's under ``lstm.`` (PyTorch
state-dict names, ``num_batches_tracked`` dropped) and one JSON document under the metadata key
``mib_bundle``. Reading checks every tensor name and shape against the architecture in the metadata.
"""

from __future__ import annotations

import json
import os

import torch
from safetensors import safe_open
from safetensors.torch import load_file

from .diffusion import Schedule
from .lstm import LstmConfig, PositionLSTM
from .transformer import build_denoiser, config_from_json
from .unet import UnetConfig

FORMAT_VERSION = 1
META_KEY = "mib_bundle"


_DTYPES = {torch.float32: "F32", torch.float16: "F16", torch.bfloat16: "BF16", torch.float64: "F64",
           torch.int64: "I64", torch.int32: "I32", torch.uint8: "U8", torch.bool: "BOOL"}


def save_safetensors(tensors: dict, path: str, metadata: dict) -> None:
    """Write a safetensors file with a fully deterministic header (tensors and metadata keys sorted).

    ``safetensors.save_file`` orders ``__metadata__`` keys through a hash map, so files with more
    than one metadata key would differ between runs; golden fixtures must be byte-reproducible.
    The file is written to a temporary name and renamed, so a failure leaves no partial file.
    """
    header = {"__metadata__": {k: metadata[k] for k in sorted(metadata)}}
    blobs, off = [], 0
    for name in sorted(tensors):
        t = tensors[name].detach().to("cpu").contiguous()
        if t.dtype not in _DTYPES:
            raise ValueError(f"tensor {name}: unsupported dtype {t.dtype}")
        b = t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b""
        header[name] = {"dtype": _DTYPES[t.dtype], "shape": list(t.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * (-len(h) % 8)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(len(h).to_bytes(8, "little"))
        f.write(h)
        for b in blobs:
            f.write(b)

    os.replace(tmp, path)


def bundle_tensors(prefix: str, state_dict: dict, f16: bool = False) -> dict:
    """State dict → bundle tensors: prefix added, ``num_batches_tracked`` dropped, f32 (or f16)."""
    out = {}
    for k, v in state_dict.items():
        if k.endswith("num_batches_tracked"):
            continue
        v = v.detach().to("cpu")
        out[prefix + k] = (v.half() if f16 else v.float()).contiguous()
    return out


def make_meta(unet_cfg: UnetConfig, lstm_cfg: LstmConfig | None, schedule: Schedule, skeleton: dict,
              canonical: dict, stats: dict, max_gap: int, provenance: dict) -> dict:
    """The ``mib_bundle`` JSON document."""
    return {
        "format_version": FORMAT_VERSION,
        "unet": unet_cfg.to_json(),
        "lstm": lstm_cfg.to_json() if lstm_cfg is not None else None,
        "schedule": schedule.to_json(),
        "skeleton": skeleton,
        "canonical": canonical,
        "stats": stats,
        "max_gap": int(max_gap),
        "provenance": provenance,
    }


def write_bundle(path: str, meta: dict, unet_sd: dict, lstm_sd: dict | None = None, f16: bool = False,
                 extra_tensors: dict | None = None, extra_meta: dict | None = None) -> None:
    """Write a bundle; ``extra_tensors``/``extra_meta`` are for golden fixtures."""
    if (lstm_sd is None) != (meta.get("lstm") is None):
        raise ValueError("LSTM weights and LSTM config must be given together")
    tensors = bundle_tensors("unet.", unet_sd, f16)
    if lstm_sd is not None:
        tensors.update(bundle_tensors("lstm.", lstm_sd, f16))
    if extra_tensors:
        tensors.update({k: v.contiguous() for k, v in extra_tensors.items()})
    md = {META_KEY: json.dumps(meta, sort_keys=True)}
    if extra_meta:
        md.update({k: json.dumps(v, sort_keys=True) for k, v in extra_meta.items()})
    save_safetensors(tensors, path, md)


def _load_strict(module: torch.nn.Module, prefix: str, tensors: dict, where: str) -> None:
    """Load ``prefix``-ed tensors into ``module``, failing on missing, unused or misshapen names."""
    want = {k: v for k, v in module.state_dict().items() if not k.endswith("num_batches_tracked")}
    got = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
    missing = sorted(set(want) - set(got))
    unused = sorted(set(got) - set(want))
    if missing or unused:
        raise ValueError(f"{where}: tensors do not match the {prefix[:-1]} architecture: "
                         f"missing {[prefix + k for k in missing]}, unused {[prefix + k for k in unused]}")
    for k, v in want.items():
        if tuple(got[k].shape) != tuple(v.shape):
            raise ValueError(f"{where}: tensor {prefix + k} has shape {tuple(got[k].shape)}, "
                             f"expected {tuple(v.shape)}")
    module.load_state_dict({k: got[k].float() for k in want}, strict=False)


def read_bundle(path: str):
    """``(meta, unet, lstm_or_None)`` with the networks in eval mode, weights upcast to f32."""
    with safe_open(path, framework="pt") as f:
        md = f.metadata() or {}
    if META_KEY not in md:
        raise ValueError(f"{path}: not a mib bundle (no {META_KEY!r} metadata)")
    meta = json.loads(md[META_KEY])
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: unsupported bundle format_version {meta.get('format_version')}")
    tensors = {k: v for k, v in load_file(path).items() if not k.startswith("golden.")}
    unet = build_denoiser(config_from_json(meta["unet"]))
    _load_strict(unet, "unet.", tensors, path)
    lstm = None
    if meta.get("lstm") is not None:
        lstm = PositionLSTM(LstmConfig.from_json(meta["lstm"]))
        _load_strict(lstm, "lstm.", tensors, path)
    stray = sorted(k for k in tensors if not k.startswith(("unet.", "lstm.")) or
                   (k.startswith("lstm.") and lstm is None))
    if stray:
        raise ValueError(f"{path}: unused tensors {stray}")
    return meta, unet.eval(), (lstm.eval() if lstm is not None else None)
