"""How much the cube's encoding and coarser float32 mantissas save, and what they cost the ``imf``
results (issue 14, goal 1: a smaller store with the ``imf`` within 1e-6 relative).

Reads the exact cube of one ``St_L`` from a paper-inner store written with float64 planes (the
encoding before float32, e.g. a store of ``sweeps/paper-inner.toml`` from an earlier version),
evaluates the paper-inner nebula grid on the float64 planes, then on each variant of them, and
prints ONE JSON object. The variants: ``"23"`` .. ``"14"`` round to float32 with that many explicit
mantissa bits (23 = plain float32), ``"cube"`` is the cube's encoding
(``pipeline.store.quantize.quantize_plane``: tail sums within 2.5e-7).

* ``imf_max_rel_diff[variant]``: the largest relative change of ``I_P`` (every level), ``Phibar``,
  ``D_peak_km`` and ``Mdot_ratio`` against the float64 evaluation (pairs where both are finite
  and the reference is non-zero);
* ``bytes[variant][codec]``: the compressed size of every ``--every``-th plane in the store's
  layout (one shard per plane of 250 x 250 chunks, fill value 0; ``store_encoding.py``'s
  encoder) under blosc codecs; the relative sizes are what matters (the full cube has 8 St_L x
  60 levels);
* ``encode_s_per_plane[variant]`` the seconds per plane of making the float32 values, and
  ``write_s_per_plane[variant][codec]`` of compressing them (best of ``REPEAT`` passes over the
  sampled planes).

Run: ``.venv/bin/python benchmarks/store_precision.py REF.zarr [--st-index 3] [--every 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import zarr
from store_encoding import encoded_bytes, keep_mantissa_bits
from zarr.codecs import BloscCodec

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.model.evaluation import evaluate_stokes  # noqa: E402
from pipeline.store import quantize  # noqa: E402
from pipeline.sweep.plan import combination_grid, make_plan  # noqa: E402
from pipeline.sweep.spec import load_spec  # noqa: E402

KEEP_BITS = (23, 20, 19, 18, 16, 14)
REPEAT = 3
CODECS = {
    "zstd5_shuffle": lambda: BloscCodec(cname="zstd", clevel=5, shuffle="shuffle"),
    "zstd5_bitshuffle": lambda: BloscCodec(cname="zstd", clevel=5, shuffle="bitshuffle"),
    "zstd1_shuffle": lambda: BloscCodec(cname="zstd", clevel=1, shuffle="shuffle"),
    # blosc's block = the whole 250 x 250 float32 chunk (its default splits it at level < 4)
    **{
        f"zstd{level}_shuffle_chunkblock": lambda level=level: BloscCodec(
            cname="zstd", clevel=level, shuffle="shuffle", blocksize=250 * 250 * 4
        )
        for level in (1, 2, 3)
    },
}


def rounded(x: np.ndarray, keep: int) -> np.ndarray:
    """float32 ``x`` with ``keep`` explicit mantissa bits (23: unchanged)."""
    return x if keep >= 23 else keep_mantissa_bits(x, keep)


def _max_rel(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    ok = np.isfinite(a) & np.isfinite(b) & (b != 0)
    return float((np.abs(a[ok] - b[ok]) / np.abs(b[ok])).max(initial=0.0))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("reference", type=Path, help="paper-inner store with float64 planes")
    p.add_argument("--st-index", type=int, default=3)
    p.add_argument("--every", type=int, default=3)
    a = p.parse_args()
    prob = zarr.open_array(str(a.reference / "cascade" / "probability"), mode="r")
    if prob.dtype != np.float64:
        raise SystemExit(f"{a.reference}: cascade/probability is {prob.dtype}, not float64")
    St_L = float(zarr.open_array(str(a.reference / "cascade" / "St_L"), mode="r")[a.st_index])
    levels = np.asarray(zarr.open_array(str(a.reference / "cascade" / "N"), mode="r")[:])
    spec = load_spec(ROOT / "sweeps" / "paper-inner.toml")
    plan, combos = make_plan(spec), combination_grid(spec)
    planes = {k: np.asarray(prob[a.st_index, k]) for k in range(levels.size)}

    def evaluate(transform):  # type: ignore[no-untyped-def]
        stream = ((int(levels[k]), transform(P)) for k, P in planes.items())
        return evaluate_stokes(St_L, stream, plan.grid, combos, params=spec.model)

    base = evaluate(lambda P: P)
    out: dict = {
        "benchmark": "store_precision",
        "reference": str(a.reference),
        "St_L": St_L,
        "planes_encoded": len(range(0, levels.size, a.every)),
        "imf_max_rel_diff": {},
        "bytes": {},
    }
    variants = {str(keep): lambda P, k=keep: rounded(P.astype(np.float32), k) for keep in KEEP_BITS}
    variants["cube"] = quantize.quantize_plane
    quantize.quantize_plane(np.ones((2, 2)))  # compile (or load) the kernel before timing it
    out["encode_s_per_plane"], out["write_s_per_plane"] = {}, {}
    for name, encode in variants.items():
        ev = evaluate(lambda P, f=encode: f(P).astype(np.float64))
        out["imf_max_rel_diff"][name] = {
            v: _max_rel(getattr(ev, v), getattr(base, v))
            for v in ("I_P", "Phibar", "D_peak_km", "Mdot_ratio")
        }
        t = time.perf_counter()
        sample = [encode(planes[k]) for k in range(0, levels.size, a.every)]
        out["encode_s_per_plane"][name] = (time.perf_counter() - t) / len(sample)
        out["bytes"][name], out["write_s_per_plane"][name] = {}, {}
        for codec, make in CODECS.items():
            best = np.inf
            for _ in range(REPEAT):  # best of REPEAT: the machine is shared
                t = time.perf_counter()
                size = sum(encoded_bytes(plane, 250, make()) for plane in sample)
                best = min(best, time.perf_counter() - t)
            out["bytes"][name][codec] = size
            out["write_s_per_plane"][name][codec] = best / len(sample)
    out["load_average"] = os.getloadavg()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
