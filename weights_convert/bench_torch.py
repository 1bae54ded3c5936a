"""PyTorch and ONNX Runtime sides of ``cargo xtask bench-vs-torch``: times the reference modules
(CPU, f32) on a mib bundle and prints one JSON object per case on stdout, the same format as mib's
``bench_fill`` example (``side``, ``case``, ``backend``, ``bundle``, ``threads``, ``times_ms``).

Runtimes (``--runtime``):

- ``torch`` (default): the modules of ``mib_ref`` in eager mode under ``torch.inference_mode``,
  ``torch.set_num_threads(N)``; ``side`` and ``backend`` are ``"torch"``.
- ``ort``: the same modules, loaded by ``read_bundle`` as for torch, exported once with
  ``torch.onnx.export`` (opset 17, the TorchScript exporter, ``dynamo=False``; the dynamo exporter
  only if that fails) and run by ``onnxruntime.InferenceSession`` on the CPU execution provider
  (``intra_op_num_threads=N``, ``inter_op_num_threads=1``, ``ORT_SEQUENTIAL``,
  ``ORT_ENABLE_ALL``); ``side`` and ``backend`` are ``"ort"``. The UNet graph has a dynamic batch
  axis on its input ``x [B, C_in, N]`` and time vector ``t [B]`` (float, diffusion step), and
  contains the time conditioning (sinusoidal embedding and ``time_mlp``). The window length is
  fixed at export (the skip crop ``min(len)`` is traced as a constant, hence a TracerWarning we
  silence), and the LSTM is exported at batch 1, the only batch it is timed at (the exporter warns
  that an LSTM with a dynamic batch and no initial-state inputs can be wrong). The ``.onnx`` files
  are cached in ``--onnx-dir`` (default ``target/bench-onnx``) under a key of the bundle's bytes,
  the torch version and the opset.

  Fairness: only the networks change. The ORT sessions are wrapped in small callables that take
  and return torch tensors (``Tensor.numpy()`` in, ``torch.from_numpy`` out, no copies on f32
  contiguous tensors) and replace ``unet(x, t)`` and ``lstm(x)``; everything else — input
  assembly, the DDIM loop of ``mib_ref.diffusion``, interpolation, the LSTM and UNet terms,
  6D → quaternion — is the same torch code as the ``torch`` side. So ``forward_*`` and
  ``lstm_b1`` compare the networks alone, and ``ddim50`` / ``fill_ddim50`` the same pipeline
  with one network runtime swapped for another.

Cases (the same shapes and step counts as ``bench_fill``):

- ``forward_b1`` / ``forward_b16``: one UNet forward on ``[B, C_in, 50]`` at t = 500.
- ``lstm_b1``: one PositionLSTM forward on ``[1, 3J, 50]``.
- ``ddim50``: the network part of one fill: one LSTM forward, then DDIM-50 (input assembly,
  UNet, sampler arithmetic, write-back) on one window with a centred 15-frame gap.
- ``fill_ddim50`` / ``fill_ddpm1000``: the Python pipeline of ``evaluate.py`` on one window
  (interpolation baseline, LSTM terms and forward, UNet terms, sampler, 6D → quaternion).
  mib's fill additionally canonicalises and de-canonicalises the window (microseconds).

Output agreement (``--dump PATH``, no timing; needs onnxruntime): writes a safetensors file with
the inputs of ``forward_b1``, ``forward_b16`` (``CASE.x``, ``CASE.t``) and ``lstm_b1``
(``lstm_b1.x``), and each case's output from torch (``CASE.torch``) and ORT (``CASE.ort``), then
prints one JSON line per case: ``{"check": "ort_vs_torch", "case", "max_abs_diff", "max_abs"}``
(``max_abs`` = the largest |torch output|), plus one for the final sample of ``ddim50`` (not
stored: mib draws its noise differently). ``bench_fill --check PATH`` runs mib on the stored
inputs.

Usage::

    weights_convert/.venv/bin/python weights_convert/bench_torch.py BUNDLE --threads 1
    weights_convert/.venv/bin/python weights_convert/bench_torch.py BUNDLE --runtime ort --threads 1
    weights_convert/.venv/bin/python weights_convert/bench_torch.py BUNDLE --dump target/check.safetensors

ORT needs ``weights_convert/requirements-bench.txt`` (onnx, onnxruntime); CI's test venv does
not have it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
import warnings

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from mib_ref.bundle import read_bundle, save_safetensors  # noqa: E402
from mib_ref.data import interpolate, lstm_terms, ortho6d_to_quat, unet_terms, unflat_cf  # noqa: E402
from mib_ref.diffusion import Schedule, ddim_sample, ddpm_sample  # noqa: E402
from mib_ref.unet import assemble_input  # noqa: E402

WINDOW, GAP = 50, 15
GAP_START = (WINDOW - GAP) // 2
FORWARD_T = 500.0
OPSET = 17
DEFAULT_ONNX_DIR = os.path.join(os.path.dirname(HERE), "target", "bench-onnx")


def export_onnx(unet, lstm, bundle: str, onnx_dir: str) -> tuple[str, str | None, str]:
    """Export the UNet (dynamic batch) and the LSTM (batch 1) to ``onnx_dir`` unless cached there;
    ``(unet_path, lstm_path_or_None, exporter)``, exporter ``"torchscript"`` or ``"dynamo"`` (read
    from the ``.exporter`` file beside a cached export)."""
    with open(bundle, "rb") as f:
        key = hashlib.sha256(f.read()).hexdigest()[:16]
    key = f"{key}-torch{torch.__version__.split('+')[0]}-op{OPSET}"
    os.makedirs(onnx_dir, exist_ok=True)
    cfg = unet.cfg
    jobs = [("unet", unet, (torch.randn(2, cfg.in_channels(), WINDOW), torch.tensor([3.0, 700.0])),
             ["x", "t"], {"x": {0: "batch"}, "t": {0: "batch"}, "out": {0: "batch"}})]
    if lstm is not None:
        jobs.append(("lstm", lstm, (torch.randn(1, 3 * cfg.n_joints, WINDOW),), ["x"], None))
    paths, exporters = {}, set()
    for net, module, example, inputs, dynamic in jobs:
        path = os.path.join(onnx_dir, f"{key}.{net}.onnx")
        paths[net] = path
        if os.path.exists(path) and os.path.exists(path + ".exporter"):
            with open(path + ".exporter") as f:
                exporters.add(f.read().strip())
            continue
        tmp = path + f".tmp{os.getpid()}"
        kw = dict(opset_version=OPSET, input_names=inputs, output_names=["out"], dynamic_axes=dynamic)
        with warnings.catch_warnings():
            # The legacy exporter's deprecation notice, the TracerWarning of the skip crop (the
            # window is fixed) and the LSTM batch warning (exported and run at batch 1).
            warnings.simplefilter("ignore")
            try:
                torch.onnx.export(module, example, tmp, dynamo=False, **kw)
                exporter = "torchscript"
            except Exception as e:  # noqa: BLE001 - reported, then the other exporter is tried
                print(f"bench_torch: TorchScript ONNX export of the {net} failed ({e}); "
                      "trying the dynamo exporter", file=sys.stderr)
                torch.onnx.export(module, example, tmp, dynamo=True, **kw)
                exporter = "dynamo"
        os.replace(tmp, path)
        with open(path + ".exporter", "w") as f:
            f.write(exporter + "\n")
        exporters.add(exporter)
    return paths["unet"], paths.get("lstm"), "+".join(sorted(exporters))


class OrtNet:
    """An ``onnxruntime.InferenceSession`` called like the torch module it was exported from:
    torch tensors in (as f32 numpy views), a torch tensor out (``torch.from_numpy``)."""

    def __init__(self, path: str, threads: int, cfg):
        import numpy as np
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self.session = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
        self.inputs = [i.name for i in self.session.get_inputs()]
        self.cfg = cfg
        self._np = np

    def __call__(self, *args: torch.Tensor) -> torch.Tensor:
        if len(args) != len(self.inputs):
            raise TypeError(f"expected {len(self.inputs)} inputs {self.inputs}, got {len(args)}")
        feeds = {n: self._np.ascontiguousarray(a.detach().cpu().numpy(), dtype=self._np.float32)
                 for n, a in zip(self.inputs, args)}
        return torch.from_numpy(self.session.run(None, feeds)[0])


def ort_networks(unet, lstm, bundle: str, onnx_dir: str, threads: int):
    """``(unet_fn, lstm_fn_or_None, exporter)``: the networks as ORT sessions."""
    unet_path, lstm_path, exporter = export_onnx(unet, lstm, bundle, onnx_dir)
    unet_fn = OrtNet(unet_path, threads, unet.cfg)
    lstm_fn = OrtNet(lstm_path, threads, lstm.cfg) if lstm is not None else None
    return unet_fn, lstm_fn, exporter


class Inputs:
    """The seeded inputs of every case (the same as ``bench_fill``'s in shape)."""

    def __init__(self, cfg):
        self.cfg = cfg
        J = cfg.n_joints
        c6 = 6 * J
        g = torch.Generator().manual_seed(11)
        self.known1 = torch.ones(WINDOW, dtype=torch.bool)
        self.known1[GAP_START:GAP_START + GAP] = False
        self.x0 = torch.randn(1, c6, WINDOW, generator=g) * 0.1
        self.post = (torch.cat([torch.randn(1, c6, WINDOW, generator=g),
                                self.known1.float()[None, None, :]], 1)
                     if cfg.cond_post_channels() else None)
        self.pre = torch.randn(1, 3 * J, WINDOW, generator=g) if cfg.cond_pre_channels() else None
        self.lstm_in = torch.randn(1, 3 * J, WINDOW, generator=g) * 20
        # A window for the fill cases: identity-ish 6D rotations, a walking trajectory.
        f = torch.arange(WINDOW, dtype=torch.float32)
        a = 0.2 * torch.sin(f[:, None] * 0.15 + torch.arange(J)[None, :])
        self.Q = torch.zeros(1, WINDOW, J, 6)
        self.Q[..., 0] = torch.cos(a)
        self.Q[..., 2] = -torch.sin(a)
        self.Q[..., 4] = 1.0
        self.X = torch.zeros(1, WINDOW, J, 3)
        self.X[0, :, 1, 0] = 2.0 * f
        self.known = self.known1[None, :]

    def unet_input(self, b: int) -> torch.Tensor:
        x = torch.randn(b, 6 * self.cfg.n_joints, WINDOW, generator=torch.Generator().manual_seed(12))
        rep = (lambda t: None if t is None else t.expand(b, -1, -1).contiguous())
        return assemble_input(self.cfg, x, rep(self.pre), rep(self.post))


def make_cases(unet, lstm, cfg, sched: Schedule, inp: Inputs) -> dict:
    """Case name → callable (None when the bundle lacks the LSTM the case needs). ``unet`` and
    ``lstm`` are the torch modules or their ORT stand-ins; nothing else differs."""
    J = cfg.n_joints

    def ddim50():
        if lstm is not None:
            lstm(inp.lstm_in)
        z = torch.randn(inp.x0.shape, generator=torch.Generator().manual_seed(3))

        def fn(x, t):
            return unet(assemble_input(cfg, x, inp.pre, inp.post), t)

        return ddim_sample(fn, sched, inp.x0, inp.known1, z, 50, prediction=cfg.prediction)

    def fill(sampler: str):
        Q, X, known = inp.Q, inp.X, inp.known
        Qi, Xi = interpolate(Q, X, known)
        if lstm is not None:
            lin, _, base = lstm_terms(lstm.cfg.residual, X, known)
            Xm = unflat_cf(base + lstm(lin), J)
            Xm = torch.where(known[:, :, None, None], X, Xm)
        else:
            Xm = Xi
        x0f, pref, postf, qi = unet_terms(cfg.variant, cfg.residual, Q, Xm, known,
                                          residual_scale=cfg.residual_scale)
        z = torch.randn(x0f.shape, generator=torch.Generator().manual_seed(7))

        def fn(x, t):
            return unet(assemble_input(cfg, x, pref, postf), t)

        if sampler == "ddim":
            x = ddim_sample(fn, sched, x0f, inp.known1, z, 50, prediction=cfg.prediction)
        else:
            x = ddpm_sample(fn, sched, x0f, inp.known1, z, generator=torch.Generator().manual_seed(8),
                            prediction=cfg.prediction)
        Qm = unflat_cf(x / cfg.residual_scale + qi if cfg.residual else x, J)
        return ortho6d_to_quat(Qm)

    return {
        "forward_b1": (lambda x=inp.unet_input(1): unet(x, torch.full((1,), FORWARD_T))),
        "forward_b16": (lambda x=inp.unet_input(16): unet(x, torch.full((16,), FORWARD_T))),
        "lstm_b1": (lambda: lstm(inp.lstm_in)) if lstm is not None else None,
        "ddim50": ddim50,
        "fill_ddim50": lambda: fill("ddim"),
        "fill_ddpm1000": lambda: fill("ddpm"),
    }


def max_abs_diff(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.double() - b.double()).abs().max())


def dump(path: str, name: str, unet, lstm, ort_unet, ort_lstm, exporter: str,
         inp: Inputs, sched: Schedule) -> None:
    """``--dump``: inputs and torch/ORT outputs to ``path``, one agreement line per case."""
    import onnxruntime as ort

    cfg = unet.cfg
    tensors, rows = {}, []
    for case, b in (("forward_b1", 1), ("forward_b16", 16)):
        x, t = inp.unet_input(b), torch.full((b,), FORWARD_T)
        tensors.update({f"{case}.x": x, f"{case}.t": t})
        tensors[f"{case}.torch"], tensors[f"{case}.ort"] = unet(x, t), ort_unet(x, t)
        rows.append(case)
    if lstm is not None:
        tensors["lstm_b1.x"] = inp.lstm_in
        tensors["lstm_b1.torch"], tensors["lstm_b1.ort"] = lstm(inp.lstm_in), ort_lstm(inp.lstm_in)
        rows.append("lstm_b1")
    meta = {"bench_check": json.dumps({"bundle": name, "torch": torch.__version__,
                                       "onnxruntime": ort.__version__, "opset": OPSET,
                                       "exporter": exporter, "t": FORWARD_T}, sort_keys=True)}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    save_safetensors({k: v.contiguous() for k, v in tensors.items()}, path, meta)
    finals = {}
    for side, (u, l) in (("torch", (unet, lstm)), ("ort", (ort_unet, ort_lstm))):
        finals[side] = make_cases(u, l, cfg, sched, inp)["ddim50"]()
    for case in rows:
        want = tensors[f"{case}.torch"]
        print(json.dumps({"check": "ort_vs_torch", "case": case, "bundle": name,
                          "max_abs_diff": max_abs_diff(tensors[f"{case}.ort"], want),
                          "max_abs": float(want.abs().max())}), flush=True)
    print(json.dumps({"check": "ort_vs_torch", "case": "ddim50", "bundle": name,
                      "max_abs_diff": max_abs_diff(finals["ort"], finals["torch"]),
                      "max_abs": float(finals["torch"].abs().max())}), flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundle")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--cases", default="forward_b1,forward_b16,lstm_b1,ddim50,fill_ddim50")
    ap.add_argument("--name", default=None, help="bundle name printed in the output")
    ap.add_argument("--runtime", choices=("torch", "ort"), default="torch",
                    help="what runs the networks: torch eager or ONNX Runtime (CPU)")
    ap.add_argument("--onnx-dir", default=DEFAULT_ONNX_DIR,
                    help="cache of the exported .onnx files (default: target/bench-onnx)")
    ap.add_argument("--dump", metavar="PATH", default=None,
                    help="write inputs and torch/ORT outputs to PATH and print their max abs "
                         "differences instead of timing")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    meta, unet, lstm = read_bundle(args.bundle)
    cfg = unet.cfg
    if cfg.window != WINDOW:
        print(f"bench_torch: the bundle's window is {cfg.window}, the cases need {WINDOW}",
              file=sys.stderr)
        return 2
    sched = Schedule.from_json(meta["schedule"])
    inp = Inputs(cfg)
    name = args.name or os.path.basename(args.bundle)
    if args.dump is not None or args.runtime == "ort":
        try:
            import onnxruntime  # noqa: F401
        except ImportError:
            print("bench_torch: onnxruntime is not installed "
                  "(pip install -r weights_convert/requirements-bench.txt)", file=sys.stderr)
            return 2
        ort_unet, ort_lstm, exporter = ort_networks(unet, lstm, args.bundle, args.onnx_dir,
                                                    args.threads)
    if args.dump is not None:
        with torch.inference_mode():
            dump(args.dump, name, unet, lstm, ort_unet, ort_lstm, exporter, inp, sched)
        return 0
    if args.runtime == "ort":
        unet, lstm = ort_unet, ort_lstm
    cases = make_cases(unet, lstm, cfg, sched, inp)
    for case in args.cases.split(","):
        fn = cases.get(case, "missing")
        if fn == "missing":
            print(f"bench_torch: unknown case {case!r}", file=sys.stderr)
            return 2
        if fn is None:
            print(f"bench_torch: {name} has no LSTM; skipping {case}", file=sys.stderr)
            continue
        with torch.inference_mode():
            for _ in range(args.warmup):
                fn()
            times = []
            for _ in range(args.reps):
                t0 = time.perf_counter()
                fn()
                times.append((time.perf_counter() - t0) * 1e3)
        threads = torch.get_num_threads() if args.runtime == "torch" else args.threads
        print(json.dumps({"side": args.runtime, "case": case, "backend": args.runtime, "bundle": name,
                          "threads": threads, "times_ms": times}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
