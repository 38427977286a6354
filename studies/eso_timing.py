"""The three ESO timings on the paper presets: final-window e_d and surge speed.

    python studies/eso_timing.py

For each shipped paper preset (seed 0, 150 s) and each ``controller.eso``
("zoh", "euler", "textbook"), prints the mean distance error over the final
30 s [m], its maximum there [m], and the mean surge speed [m/s], as the
Markdown table in docs/paper-notes.md.
"""

import bsrtrack as bt

PRESETS = ("paper-straight", "paper-circle", "paper-straight-los", "paper-circle-los",
           "adrc-plus-straight", "adrc-plus-circle")
TIMINGS = ("zoh", "euler", "textbook")


def main():
    print("| preset | " + " | ".join(f"`{t}` e_d [m] (max)" for t in TIMINGS)
          + " | " + " | ".join(f"`{t}` surge [m/s]" for t in TIMINGS) + " |")
    print("|---" * (1 + 2 * len(TIMINGS)) + "|")
    for name in PRESETS:
        runs = [bt.simulate(bt.load_scenario(name, [f'controller.eso="{t}"']), record_every=0)
                for t in TIMINGS]
        cells = []
        for r in runs:
            m = r.metrics
            cells.append(f"{m['ed_ss']:.4f} ({m['ed_ss_max']:.4f})" if r.success
                         else f"{r.message}")
        cells += [f"{r.metrics['surge_ss']:.4f}" for r in runs]
        print(f"| `{name}` | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
