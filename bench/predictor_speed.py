"""Speed of a Social-PEC forecast against the machine's limit and a plain torch version.

Prints, on the chosen threads: the median and p90 time of a deterministic 12-step forecast of a
30-pedestrian scene with every neighbour in context, of 20 sampled rollouts (fp32 and bf16 eager, and
fp32 with the compiled kernels of ``SocialPECNet.set_inference``), and of the same
deterministic forecast through a plain torch transcription of the paper's layers (broadcast PEC,
nn.Conv1d, nn.MaxPool1d); the FLOPs of one forecast and the rate achieved beside a large matrix
product on the same threads.

    python bench/predictor_speed.py [--threads 1] [--peds 30] [--repeats 15]
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import dataclasses
import importlib.util
import itertools
import statistics
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from docs_page import targets_data, targets_md, write
from torch import nn

from simcrowd.prediction.predictors.social_pec import (
    PEC,
    Encoder,
    SocialPECConfig,
    SocialPECNet,
    encode_fused,
    rollout,
)


def scene(m: int, seed: int = 0) -> torch.Tensor:
    """``m`` walkers crossing a 12 m circle, 8 observed steps of 0.4 s."""
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0, 2 * np.pi, m)
    start = 6 * np.c_[np.cos(ang), np.sin(ang)]
    vel = -start / np.linalg.norm(start, axis=1, keepdims=True) * rng.uniform(0.4, 0.6, (m, 1))
    return torch.tensor(start[:, None] + vel[:, None] * np.arange(8)[None, :, None], dtype=torch.float32)


class PlainPEC(nn.Module):
    """The paper's operator by broadcasting, as a first transcription would write it."""

    def __init__(self, pec: PEC) -> None:
        super().__init__()
        self.pec = pec

    def forward(self, phi: torch.Tensor) -> torch.Tensor:
        p = self.pec.patterns
        t_out = phi.shape[1] - p.shape[1] + 1
        total = sum(
            ((phi[:, k : k + t_out, None] - p[:, k]).square().sum(-1) + self.pec.eps_m**2).sqrt()
            for k in range(p.shape[1])
        )
        assert isinstance(total, torch.Tensor)  # a pattern has at least one step, so the sum is a tensor
        return -self.pec.log_scale.exp() * torch.log(total) + self.pec.bias


class PlainEncoder(nn.Module):
    def __init__(self, enc: Encoder) -> None:
        super().__init__()
        self.pec = PlainPEC(enc.pec)
        n = enc.pec.patterns.shape[0]
        self.conv = nn.Conv1d(n, enc.conv.out_features, enc.kernel)
        assert self.conv.bias is not None  # Conv1d is built with its bias (the default)
        with torch.no_grad():  # the same weights in Conv1d's layout
            self.conv.weight.copy_(enc.conv.weight.view(-1, enc.kernel, n).transpose(1, 2))
            self.conv.bias.copy_(enc.conv.bias)

    def forward(
        self, phi: torch.Tensor, *, activate: bool = True, conv_dtype: torch.dtype = torch.float32
    ) -> torch.Tensor:
        assert conv_dtype == torch.float32  # the plain reference runs as trained
        x = torch.tanh(self.pec(phi)).transpose(1, 2)
        x = F.max_pool1d(x, 2, 2, ceil_mode=True)
        y = self.conv(x).transpose(1, 2).flatten(1)
        return torch.tanh(y) if activate else y


def with_encoders(net: SocialPECNet, make: Callable[[Encoder], nn.Module]) -> SocialPECNet:
    """A copy of ``net`` in inference with each encoder replaced by ``make(encoder)``."""
    out = SocialPECNet(net.config)
    out.load_state_dict(net.state_dict())
    out.target_enc = make(net.target_enc)  # type: ignore[assignment]
    out.context_enc = make(net.context_enc)  # type: ignore[assignment]
    return out.eval()


def plain_net(net: SocialPECNet) -> SocialPECNet:
    return with_encoders(net, PlainEncoder)


class ExportedEncoder(nn.Module):
    """An encoder's inference function (``encode_fused``, what the compiled kernels run) exported to
    another runtime, in the place of ``Encoder.fused``: ONNX Runtime or OpenVINO, the candidates the
    speed issue names beside ``torch.compile``. Measured here, not shipped."""

    def __init__(self, enc: Encoder, runtime: str, threads: int) -> None:
        super().__init__()
        self.calls = {act: _export(_EncoderFn(enc, act), runtime, threads) for act in (True, False)}

    def fused(
        self, phi: torch.Tensor, *, activate: bool, conv_dtype: torch.dtype = torch.float32
    ) -> torch.Tensor:
        assert conv_dtype == torch.float32  # exported in fp32
        return self.calls[activate](phi)


class _EncoderFn(nn.Module):
    """``encode_fused`` over an encoder's weights, as a module an exporter can trace."""

    def __init__(self, enc: Encoder, activate: bool) -> None:
        super().__init__()
        *weights, self.eps2, self.kernel = enc.fused_args()
        self.w, self.bias, self.neg_scale, self.conv_w, self.conv_b = (t.detach().clone() for t in weights)
        self.activate = activate

    def forward(self, phi: torch.Tensor) -> torch.Tensor:
        # Plain attributes, not buffers: the exported graph holds them as its constants.
        w = (self.w, self.bias, self.neg_scale, self.conv_w, self.conv_b)
        return encode_fused(phi, *w, self.eps2, self.kernel, self.activate)


def _export(fn: nn.Module, runtime: str, threads: int) -> Callable[[torch.Tensor], torch.Tensor]:
    """``fn`` of tracks ``(B, 8, 2)``, any B, run by ``runtime`` on ``threads``."""
    x = torch.randn(64, 8, 2)
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporters' own deprecations
        if runtime == "onnxruntime":
            import onnxruntime as ort

            path = str(Path(tmp) / "encoder.onnx")
            torch.onnx.export(
                fn, (x,), path, input_names=["phi"], dynamic_axes={"phi": {0: "b"}}, dynamo=False
            )
            so = ort.SessionOptions()
            so.intra_op_num_threads, so.inter_op_num_threads = threads, 1
            sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
            return lambda phi: torch.from_numpy(sess.run(None, {"phi": phi.numpy()})[0])
        import openvino as ov

        model = ov.convert_model(fn, example_input=x)
        model.reshape({0: [-1, 8, 2]})
        cfg = {
            "INFERENCE_NUM_THREADS": threads,
            "INFERENCE_PRECISION_HINT": "f32",
            "PERFORMANCE_HINT": "LATENCY",
        }
        req = ov.Core().compile_model(model, "CPU", cfg).create_infer_request()
        return lambda phi: torch.from_numpy(req.infer({0: phi.numpy()})[0].copy())


def exported_net(net: SocialPECNet, runtime: str, threads: int) -> SocialPECNet:
    """A copy of ``net`` whose encoders run in ``runtime``, through the compiled kernels' path."""
    out = with_encoders(net, lambda enc: ExportedEncoder(enc, runtime, threads))
    out.inference = "compiled"  # SocialPECNet.forward then calls each encoder's ``fused``
    return out


def runtimes() -> list[str]:
    """The exported runtimes installed here (neither is a simcrowd dependency)."""
    return [name for name in ("onnxruntime", "openvino") if importlib.util.find_spec(name) is not None]


def forecast_flops(cfg: SocialPECConfig, m: int, horizon: int, k: int) -> dict[str, float]:
    """Arithmetic of one forecast: matrix-product FLOPs (2 per multiply-add) and element-wise ops."""
    t1 = cfg.obs_len - cfg.kernel + 1
    t2 = -(-t1 // 2)
    te = cfg.encoded_len

    def encoder(n: int, c: int) -> tuple[float, float]:
        mm = 2 * (t1 * cfg.kernel * 4 * n) + 2 * (te * cfg.kernel * n * c)  # distances, convolution
        ew = (
            t1 * cfg.kernel * n * 2 + t1 * n + t2 * n * 4 + te * c * 2
        )  # clamp+sqrt, sum, pool/log/scale/tanh
        return mm, ew

    widths = [cfg.target_channels * te + cfg.context_channels * te, *cfg.hidden, 5]
    head = sum(2 * a * b for a, b in itertools.pairwise(widths))
    tm, tw = encoder(cfg.target_patterns, cfg.target_channels)
    cm, cw = encoder(cfg.context_patterns, cfg.context_channels)
    steps = horizon * k
    pairs = m * (m - 1)
    return {
        "matmul": steps * (m * (tm + head) + pairs * cm),
        "elementwise": steps * (m * tw + pairs * cw),
        "context_passes": steps * pairs,
    }


def timed(fn, repeats: int) -> list[float]:
    fn()  # warm-up
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def matmul_rate(repeats: int = 5, n: int = 2048, dtype: torch.dtype = torch.float32) -> float:
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    return 2 * n**3 / statistics.median(timed(lambda: a @ b, repeats)) / 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--peds", type=int, default=30)
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--matmul-size", type=int, default=2048, help="side of the reference matrix product")
    ap.add_argument("--page", help="write the figures to this results page (markdown)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    net = SocialPECNet(SocialPECConfig()).eval()  # paper sizes, every neighbour in context
    hist = scene(args.peds)
    gen = torch.Generator().manual_seed(0)

    def det() -> None:
        rollout(net, hist, horizon=12, n_samples=0)

    def sampled() -> None:
        rollout(net, hist, horizon=12, n_samples=args.samples, generator=gen)

    plain = plain_net(net)
    with torch.no_grad():
        a, _ = rollout(net, hist, horizon=12, n_samples=0)
        b, _ = rollout(plain, hist, horizon=12, n_samples=0)
    assert torch.allclose(a, b, atol=1e-3), "plain and fast versions disagree"

    t_plain = timed(lambda: rollout(plain, hist, horizon=12, n_samples=0), max(3, args.repeats // 3))
    rate = matmul_rate(n=args.matmul_size)
    f1 = forecast_flops(net.config, args.peds, 12, 1)
    total = f1["matmul"] + f1["elementwise"]
    med = statistics.median
    print(f"threads {args.threads}, {args.peds} pedestrians, 12 steps, every neighbour in context")
    print(f"  plain torch transcription (baseline)  median {med(t_plain) * 1e3:7.1f} ms")
    print(
        f"  one forecast: {f1['context_passes']:.0f} context-encoder passes, "
        f"{f1['matmul'] / 1e9:.2f} GFLOP in matrix products "
        f"+ {f1['elementwise'] / 1e9:.2f} G element-wise ops"
    )
    radius_net = SocialPECNet(dataclasses.replace(net.config, context_radius_m=4.0)).eval()
    radius_net.load_state_dict(net.state_dict())
    near = float(((hist[:, None, -1] - hist[None, :, -1]).norm(dim=-1) <= 4.0).sum() - args.peds)
    results = {}
    for precision, inference in (("fp32", "eager"), ("bf16", "eager"), ("fp32", "compiled")):
        for n in (net, radius_net):
            n.set_inference("eager").set_precision(precision).set_inference(inference)
        label = precision if inference == "eager" else f"{precision}, {inference}"
        t_det = timed(det, args.repeats)
        t_smp = timed(sampled, max(3, args.repeats // 3))
        t_rad = timed(lambda: rollout(radius_net, hist, horizon=12, n_samples=0), args.repeats)
        results[label] = (med(t_det), med(t_smp), med(t_rad))
        print(f"  [{label}]")
        print(
            f"    deterministic   median {med(t_det) * 1e3:7.1f} ms  "
            f"p90 {np.percentile(t_det, 90) * 1e3:7.1f} ms"
            f"  ({med(t_plain) / med(t_det):.1f}x faster than the baseline)"
        )
        print(
            f"    {args.samples} samples      median {med(t_smp) * 1e3:7.1f} ms  "
            f"= {med(t_smp) / med(t_det):.1f}x deterministic"
        )
        print(
            f"    achieved {total / med(t_det) / 1e9:.1f} G ops/s "
            f"(matrix products {f1['matmul'] / med(t_det) / 1e9:.1f} GFLOP/s)"
        )
        print(
            f"    4 m context radius (shipped): median {med(t_rad) * 1e3:7.1f} ms "
            f"({near:.0f} of {args.peds * (args.peds - 1)} pairs at the first step)"
        )
    # The exported runtimes against eager's deterministic forecast (tolerance 1e-4 m).
    with torch.inference_mode():
        eager_paths, _ = rollout(net.set_inference("eager"), hist, horizon=12, n_samples=0)
    exported = {}
    for runtime in runtimes():
        ex, ex_radius = (
            exported_net(net, runtime, args.threads),
            exported_net(radius_net, runtime, args.threads),
        )
        with torch.inference_mode():
            paths, _ = rollout(ex, hist, horizon=12, n_samples=0)
        t_det = timed(lambda e=ex: rollout(e, hist, horizon=12, n_samples=0), args.repeats)
        t_smp = timed(
            lambda e=ex: rollout(e, hist, horizon=12, n_samples=args.samples, generator=gen),
            max(3, args.repeats // 3),
        )
        t_rad = timed(lambda e=ex_radius: rollout(e, hist, horizon=12, n_samples=0), args.repeats)
        exported[runtime] = (med(t_det), med(t_smp), med(t_rad), float((paths - eager_paths).abs().max()))
        print(
            f"  [fp32, {runtime} encoders] deterministic {med(t_det) * 1e3:7.1f} ms, {args.samples} samples "
            f"{med(t_smp) * 1e3:7.1f} ms, 4 m radius {med(t_rad) * 1e3:7.1f} ms; "
            f"largest |difference| from eager {exported[runtime][3]:.1e} m"
        )
    rate_bf16 = matmul_rate(n=args.matmul_size, dtype=torch.bfloat16)
    print(
        f"  a {args.matmul_size}^2 matmul on the same threads: fp32 {rate:.1f} GFLOP/s, "
        f"bf16 {rate_bf16:.1f} GFLOP/s"
    )
    # The targets hold the faster of the fp32 kernels (compiled ones within eager's own rounding).
    fastest = min(("fp32", "fp32, compiled"), key=lambda k: results[k][0])
    d, k, r = results[fastest]
    print(f"  targets ({fastest}, the faster fp32 kernels):")
    checks = []
    for what, got, target in (
        ("deterministic, every neighbour", f"{d * 1e3:.1f} ms", "<= 35 ms"),
        ("deterministic, 4 m radius", f"{r * 1e3:.1f} ms", "<= 10 ms"),
        (f"{args.samples} samples / deterministic", f"{k / d:.1f}x", "<= 10x"),
    ):
        ok = float(got.rstrip("msx ")) <= float(target.strip("<= msx"))
        checks.append((f"{what} {target} ({fastest})", ok, got))
        print(f"    {what:<34} {got:>9}  target {target:<8} {'met' if ok else 'MISSED'}")
    laws = error_laws(hist, args.samples, args.repeats)
    if args.page:
        rows = [
            {
                "kernels": label,
                "deterministic_ms": 1e3 * t[0],
                "sampled_ms": 1e3 * t[1],
                "radius_4m_ms": 1e3 * t[2],
            }
            for label, t in results.items()
        ]
        table = "\n".join(
            f"| {r['kernels']} | {r['deterministic_ms']:.1f} | {r['sampled_ms']:.1f} | "
            f"{t[1] / t[0]:.1f} | {r['radius_4m_ms']:.1f} |"
            for r, t in zip(rows, results.values(), strict=True)
        )
        law_table = "\n".join(
            f"| {name} | {1e3 * t:.1f} | {t / laws['social-pec'] - 1:+.1%} |" for name, t in laws.items()
        )
        body = (
            f"One Social-PEC forecast, 12 steps, of {args.peds} walkers crossing a 12 m circle (the "
            f"paper's sizes, untrained weights), on {args.threads} thread(s), median of {args.repeats} "
            f"(sampled: of {max(3, args.repeats // 3)}). *every neighbour*: all "
            f"{args.peds * (args.peds - 1)} pairs in context; *4 m radius*: the shipped models' "
            f"context ({near:.0f} pairs at the first step). The plain torch transcription of the "
            f"paper's layers (the baseline): {med(t_plain) * 1e3:.1f} ms. One forecast is "
            f"{f1['matmul'] / 1e9:.2f} GFLOP of matrix products and {f1['elementwise'] / 1e9:.2f} G "
            f"element-wise operations; a {args.matmul_size}^2 matrix product on the same threads "
            f"runs at {rate:.1f} GFLOP/s in fp32 and {rate_bf16:.1f} in bf16.\n\n"
            f"| kernels | deterministic, every neighbour (ms) | {args.samples} samples (ms) | "
            "samples / deterministic | deterministic, 4 m radius (ms) |\n"
            "|---|---:|---:|---:|---:|\n"
            + table
            + "\n\n"
            + exported_md(exported, results["fp32, compiled"], args.samples)
            + f"## Error laws\n\nA whole forecast with its calibration, {args.samples} samples, the shipped "
            "all-data weights, fp32 eager, against the Gaussian in the same run (target: at most +10 %).\n\n"
            "| predictor | median (ms) | against the Gaussian |\n|---|---:|---:|\n" + law_table + "\n\n"
            "## Targets\n\n" + targets_md(checks)
        )
        data = {
            "rows": rows,
            "plain_ms": 1e3 * med(t_plain),
            "laws_ms": {k: 1e3 * v for k, v in laws.items()},
            "exported": {
                k: {
                    "deterministic_ms": 1e3 * v[0],
                    "sampled_ms": 1e3 * v[1],
                    "radius_4m_ms": 1e3 * v[2],
                    "max_diff_m": v[3],
                }
                for k, v in exported.items()
            },
            "targets": targets_data(checks),
        }
        print(write(args.page, "Social-PEC forecast speed", body, data))


def exported_md(
    exported: dict[str, tuple[float, float, float, float]], compiled: tuple[float, float, float], samples: int
) -> str:
    """The exported runtimes' section of the page (empty if none is installed)."""
    if not exported:
        return ""
    rows = "\n".join(
        f"| {name} | {1e3 * d:.1f} ({d / compiled[0]:.2f}x) | {1e3 * k:.1f} ({k / compiled[1]:.2f}x) | "
        f"{1e3 * r:.1f} ({r / compiled[2]:.2f}x) | {diff:.1e} |"
        for name, (d, k, r, diff) in exported.items()
    )
    return (
        "## Exported runtimes\n\nThe compiled kernels' encoder function (`encode_fused`) exported to the "
        "runtimes the speed issue names, in fp32, the rest of the forecast as above (measured here, not "
        "shipped; neither runtime is a simcrowd dependency). In brackets: against the compiled kernels in "
        "the same run.\n\n"
        f"| runtime | deterministic, every neighbour (ms) | {samples} samples (ms) | "
        "deterministic, 4 m radius (ms) | largest difference from eager (m) |\n|---|---:|---:|---:|---:|\n"
        + rows
        + "\n\n"
    )


def error_laws(hist: torch.Tensor, samples: int, repeats: int) -> dict[str, float]:
    """A whole forecast (the predictor with its calibration) under each error law, the shipped
    all-data weights, against the Gaussian in the same run; and a region at a new level."""
    from simcrowd.core.types import History
    from simcrowd.prediction.predictors.registry import make_predictor

    h = History.full(hist.double().numpy())
    med = statistics.median
    print(f"  error laws: the forecast with its calibration, {samples} samples (shipped weights, fp32)")
    base = None
    out = {}
    for name in ("social-pec", "social-pec-t", "social-pec-conformal"):
        pred = make_predictor(name, fold="all")
        rng = np.random.default_rng(0)
        t = med(timed(lambda p=pred, g=rng: p.forecast(h, horizon=12, n_samples=samples, rng=g), repeats))
        base = base or t
        out[name] = t
        print(
            f"    {name:<22} median {t * 1e3:7.1f} ms  {t / base - 1:+6.1%} vs the Gaussian (target <= +10 %)"
        )
        fc = pred.forecast(h, horizon=12, n_samples=samples, rng=rng)
        levels = iter(np.linspace(0.5, 0.99, 1000))
        t_r = med(timed(lambda f=fc, it=levels: f.law.radius_sq(float(next(it)), 12), repeats))
        print(f"    {'':<22} a region at a new level: {t_r * 1e6:.0f} us, no forward pass")
    return out


if __name__ == "__main__":
    main()
