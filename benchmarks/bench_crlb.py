"""CRLB stage: the batched closed form against ``numpy.linalg.inv`` on the same Fisher matrices.

A "receiver evaluation" is one receiver of one candidate: its 4 x 4 Fisher matrix over
``K`` links (satellites and HAPS) and the 3D CRLB ``sqrt(tr [I^-1]_{1:3,1:3})``. Two rows:

* ``from links``: hapsplan's ``fisher_sums`` + ``crlb_3d_from_sums`` against
  ``fisher_matrix`` + ``np.linalg.inv`` + trace, both from the same unit vectors and weights;
* ``inverse only``: ``crlb_3d_from_sums`` on precomputed sums against ``np.linalg.inv`` on the
  precomputed matrices of the same links.

The answers are checked to agree to 1e-9 (relative) before timing.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import best_of_pair, table, write_csv  # noqa: E402


def links(n_eval: int, n_links: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random links above 10 deg elevation with LOS/NLOS weights (some links unused)."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(0.0, 2 * np.pi, (n_eval, n_links))
    el = np.arcsin(rng.uniform(np.sin(np.radians(10.0)), 1.0, (n_eval, n_links)))
    u = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=-1)
    psi = rng.choice([0.0, 1.0 / 100.0, 1.0 / 900.0], size=(n_eval, n_links), p=[0.2, 0.4, 0.4])
    psi[:, :5] = 1.0 / 100.0  # every receiver observable
    return u, psi


def run(quick: bool = False) -> list[dict]:
    from hapsplan.crlb import crlb_3d_from_sums, fisher_matrix, fisher_sums

    n_eval = 200_000 if quick else 1_000_000
    n_links = 20  # about 9 GPS satellites above the mask plus up to 8 HAPS (and spare slots)
    chunk = 100_000  # the scenario evaluates batches of this order (50 candidates x N receivers)
    u, psi = links(n_eval, n_links)
    n_used = np.count_nonzero(psi > 0, axis=-1)
    repeat = 3 if quick else 5

    def ours_links():
        for s in range(0, n_eval, chunk):
            crlb_3d_from_sums(
                fisher_sums(u[s : s + chunk], psi[s : s + chunk]), n_used[s : s + chunk]
            )

    def inv_links():
        for s in range(0, n_eval, chunk):
            f = fisher_matrix(u[s : s + chunk], psi[s : s + chunk])
            np.sqrt(np.trace(np.linalg.inv(f)[..., :3, :3], axis1=-2, axis2=-1))

    sums = fisher_sums(u, psi)
    mats = fisher_matrix(u, psi)
    ours = crlb_3d_from_sums(sums, n_used)
    ref = np.sqrt(np.trace(np.linalg.inv(mats)[..., :3, :3], axis1=-2, axis2=-1))
    rel = float(np.max(np.abs(ours - ref) / ref))
    assert rel < 1e-9, rel

    def ours_inv():
        crlb_3d_from_sums(sums, n_used)

    def inv_inv():
        np.sqrt(np.trace(np.linalg.inv(mats)[..., :3, :3], axis1=-2, axis2=-1))

    rows = []
    for what, a, b in (("from links", ours_links, inv_links), ("inverse only", ours_inv, inv_inv)):
        t_ours, t_inv = best_of_pair(a, b, repeat)
        rows.append(
            {
                "stage": what,
                "receiver_evals": n_eval,
                "links": n_links,
                "hapsplan_Mevals_s": n_eval / t_ours / 1e6,
                "numpy_inv_Mevals_s": n_eval / t_inv / 1e6,
                "ratio": t_inv / t_ours,
                "max_rel_diff": rel,
            }
        )
    return rows


def main(quick: bool = False) -> list[dict]:
    rows = run(quick)
    print("\n## CRLB stage: closed form vs numpy.linalg.inv (ratio = speed-up)\n")
    print(table(rows))
    write_csv("crlb", rows)
    return rows


if __name__ == "__main__":
    main("--quick" in sys.argv)
