"""Final-window e_d of the compiled RTI NMPC against CasADi/IPOPT, cell by cell.

    python bench/nmpc_agreement.py

On `adrc-plus-straight` and `adrc-plus-circle` (150 s, seed 0): the nominal
plant and three mismatch draws (every plant parameter scaled by U[0.6, 1.4]
independently, draws 1-3 of ``numpy.random.default_rng``; the controller
keeps the nominal model).  The cells of ``tests/test_nmpc_rti.py``'s slow
agreement test; prints a Markdown table (about 2 minutes, IPOPT's runs).
"""

import dataclasses

import numpy as np

import bsrtrack as bt
from bsrtrack.nmpc import NMPCConfig

PLANT_KEYS = ("m11", "m22", "m33", "d11", "d22", "d33")


def scenario(name, draw):
    base = bt.load_scenario(name)
    if draw is None:
        return base
    rng = np.random.default_rng(draw)
    return bt.load_scenario(name, [f"plant.{k}={getattr(base.plant, k) * rng.uniform(0.6, 1.4)}"
                                   for k in PLANT_KEYS])


def main():
    print("| scenario | plant | RTI e_d [mm] | IPOPT e_d [mm] | RTI / IPOPT - 1 | failed solves "
          "(RTI / IPOPT) | status |")
    print("|---|---|---|---|---|---|---|")
    for name in ("adrc-plus-straight", "adrc-plus-circle"):
        for draw in (None, 1, 2, 3):
            sc = scenario(name, draw)
            r = [bt.simulate(dataclasses.replace(sc, controller=NMPCConfig(solver=s)),
                             record_every=0, progress=None) for s in ("rti", "ipopt")]
            ed = [x.metrics["ed_ss"] * 1e3 for x in r]
            print(f"| `{name}` | {'nominal' if draw is None else f'draw {draw}'} | "
                  f"{ed[0]:.4f} | {ed[1]:.4f} | {100 * (ed[0] / ed[1] - 1):+.2f}% | "
                  f"{int(r[0].metrics['nmpc_failed_solves'])} / "
                  f"{int(r[1].metrics['nmpc_failed_solves'])} | "
                  f"{r[0].status} / {r[1].status} |", flush=True)


if __name__ == "__main__":
    main()
