"""How much a coarser float32 mantissa would save, and what it would cost the ``imf`` results
(issue 14, goal 1: a smaller store with the ``imf`` within 1e-6 relative).

Reads the exact cube of one ``St_L`` from a paper-inner store written with float64 planes (the
encoding before float32, e.g. a store of ``sweeps/paper-inner.toml`` from an earlier version),
evaluates the paper-inner nebula grid on the float64 planes, then on the planes rounded to
float32 with ``keep`` explicit mantissa bits (23 = plain float32), and prints ONE JSON object:

* ``imf_max_rel_diff[keep]``: the largest relative change of ``I_P`` (every level), ``Phibar``,
  ``D_peak_km`` and ``Mdot_ratio`` against the float64 evaluation (pairs where both are finite
  and the reference is non-zero);
* ``bytes[keep][codec]``: the compressed size of every ``--every``-th plane in the store's
  layout (one shard per plane of 250 x 250 chunks, fill value 0; ``store_encoding.py``'s
  encoder) under blosc codecs; the relative sizes are what matters (the full cube has 8 St_L x
  60 levels).

Run: ``.venv/bin/python benchmarks/store_precision.py REF.zarr [--st-index 3] [--every 3]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import zarr
from store_encoding import encoded_bytes, keep_mantissa_bits
from zarr.codecs import BloscCodec

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.model.evaluation import evaluate_stokes  # noqa: E402
from pipeline.sweep.plan import combination_grid, make_plan  # noqa: E402
from pipeline.sweep.spec import load_spec  # noqa: E402

KEEP_BITS = (23, 20, 19, 18, 16, 14)
CODECS = {
    "zstd5_shuffle": lambda: BloscCodec(cname="zstd", clevel=5, shuffle="shuffle"),
    "zstd5_bitshuffle": lambda: BloscCodec(cname="zstd", clevel=5, shuffle="bitshuffle"),
    "zstd1_shuffle": lambda: BloscCodec(cname="zstd", clevel=1, shuffle="shuffle"),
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
    for keep in KEEP_BITS:
        ev = evaluate(
            lambda P, k=keep: rounded(P.astype(np.float32), k).astype(np.float64)
        )
        out["imf_max_rel_diff"][keep] = {
            v: _max_rel(getattr(ev, v), getattr(base, v))
            for v in ("I_P", "Phibar", "D_peak_km", "Mdot_ratio")
        }
        sample = [
            rounded(planes[k].astype(np.float32), keep) for k in range(0, levels.size, a.every)
        ]
        out["bytes"][keep] = {
            name: sum(encoded_bytes(plane, 250, make()) for plane in sample)
            for name, make in CODECS.items()
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
