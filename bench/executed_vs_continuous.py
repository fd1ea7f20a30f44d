"""The executed (exact, fixed-step) design against the continuous one: certified decay
rates over one period of every fleet in scenarios/, delay 0 and 1 (docs/design.md,
"Observer speed"; README's measured table).

    python bench/executed_vs_continuous.py          (about 10 s)

Columns: the continuous design's rate, the executed design's rate with the gentlest gains
(decay 0, unit network weight: the design before the speed search), the executed design's
rate as chosen, the ratio chosen / continuous, the chosen observer decay and network weight,
and the plant's floor max Re eig(A_i + B_i F_i), which no design can beat.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.design import _bundles, _objective_rate, design_fleet  # noqa: E402
from shared.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    print("| scenario | delay | continuous (1/s) | executed, gentlest gains | executed, chosen | ratio chosen/continuous "
          "| observer decay, network weight | plant floor |")
    print("|---|---|---|---|---|---|---|---|")
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        for delay in (0, 1):
            fd = design_fleet(load_scenario(path).with_overrides(delay=delay))
            r, ch = fd.rates, fd.choices
            gentle = _objective_rate(fd.scenario, _bundles(fd.scenario, "exact", fd.continuous, 1.0, 0.0)[0])
            print(f"| {path.stem} | {delay} | {r['continuous']:+.4f} | {gentle:+.4f} | {r['executed']:+.4f} | "
                  f"{r['ratio']:.4f} | {ch['observer_decay']['value']:.3g} /s, {ch['network_weight']['value']:g} | "
                  f"{r['plant_floor']:+.4f} |")


if __name__ == "__main__":
    main()
