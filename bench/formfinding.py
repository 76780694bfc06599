"""Form-finding benchmark: time to find the self-equilibrium of n = 3 spines of 3, 30 and 300 layers.

    python bench/formfinding.py          (one command; BLAS pinned to one thread)

Each spine is timed with ``formfinding.adaptive_force_density`` (symmetry-
reduced sparse Gauss-Newton) and, in the same run, against a baseline: the
same structure with its symmetry declaration removed, so the solver works on
every node (the plain sparse Gauss-Newton a non-symmetric structure gets).
Target (issue 3): the 300-layer spine within 1 s.  The script prints
seconds, iterations, the speed-up over the baseline and PASS / MISS.
"""
from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flowgraph_nodes.structure.formfinding import FormFindingError, adaptive_force_density  # noqa: E402
from flowgraph_nodes.structure.tensegrity import spine  # noqa: E402

TARGET_300 = 1.0   # seconds


def timed(structure, repeat: int, max_iterations: int = 100) -> tuple[float, int, str]:
    best, its, status = float("inf"), 0, "ok"
    for _ in range(repeat):
        t0 = time.perf_counter()
        try:
            res = adaptive_force_density(structure, max_iterations=max_iterations)
            its = res.iterations
        except FormFindingError as exc:
            status = f"failed: {str(exc)[:60]}"
        best = min(best, time.perf_counter() - t0)
    return best, its, status


def main() -> int:
    print(f"{'layers':>6} {'nodes':>6} {'members':>7} {'reduced s':>10} {'its':>4} {'full s':>9} {'its':>4}"
          f" {'speed-up':>8}  status")
    results = {}
    for m, repeat in ((3, 20), (30, 5), (300, 1)):
        s = spine(3, m)
        plain = s.replace(meta={k: v for k, v in s.meta.items() if k != "cyclic_symmetry"})
        t_red, it_red, st_red = timed(s, repeat, max_iterations=400 if m == 300 else 100)
        t_full, it_full, st_full = timed(plain, 1 if m == 300 else repeat, max_iterations=60 if m == 300 else 100)
        results[m] = t_red
        print(f"{m:6d} {s.node_count:6d} {s.member_count:7d} {t_red:10.4f} {it_red:4d} {t_full:9.4f} {it_full:4d}"
              f" {t_full / t_red:7.1f}x  {st_red}{'' if st_full == 'ok' else ' (baseline ' + st_full + ')'}")
    verdict = "PASS" if results[300] <= TARGET_300 else "MISS"
    print(f"300 layers: {results[300]:.2f} s, target {TARGET_300:.1f} s: {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
