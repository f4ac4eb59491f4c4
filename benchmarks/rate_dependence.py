"""Rate dependence of the quick study: dissipated energy per cycle against drive frequency and inertial number.

    .venv/bin/python benchmarks/rate_dependence.py [STUDY] [--frequencies 5,10,20,40,80] [--out results]
        [override ...]

Runs the study at each frequency (finished runs are reused), prints a table f, I (with and without the
mass scaling), E_d ± cycle-to-cycle std, peak force, wall time, and writes rate_dependence.csv and
rate_dependence.png into OUT/<study>/. Cost on studies/quick.yaml (5 cycles): the oscillation stage grows
as 1/f — 5 Hz costs about 4x the 20 Hz run; the whole default sweep is roughly 15 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
from pathlib import Path

from vppsim.accuracy.plotting import plot_rate_dependence
from vppsim.accuracy.rate import DEFAULT_FREQUENCIES, rate_dependence
from vppsim.spec.load import load_spec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("study", nargs="?", default="studies/quick.yaml")
    parser.add_argument("overrides", nargs="*", help="KEY.PATH=VALUE overrides applied to every run")
    parser.add_argument("--frequencies", default=",".join(f"{f:g}" for f in DEFAULT_FREQUENCIES))
    parser.add_argument("--out", default="results")
    arguments = parser.parse_args()

    spec = load_spec(arguments.study, arguments.overrides)
    frequencies = [float(item) for item in arguments.frequencies.split(",")]
    points = rate_dependence(
        spec, frequencies, arguments.out, progress=lambda i, n, f: print(f"[{i + 1}/{n}] f = {f:g} Hz", flush=True)
    )
    print(f"{'f [Hz]':>7} {'I':>9} {'I (rho phys)':>12} {'E_d [mJ]':>16} {'F_peak [N]':>14} {'wall [s]':>9}")
    for point in points:
        if not point.completed:
            print(f"{point.frequency:>7g}  FAILED ({point.run_directory})")
            continue
        print(
            f"{point.frequency:>7g} {point.inertial_number:>9.2e} {point.physical_inertial_number:>12.2e} "
            f"{1e3 * point.dissipated_energy:>9.4g}±{1e3 * point.dissipated_energy_std:<6.2g} "
            f"{point.peak_force:>8.4g}±{point.peak_force_std:<5.2g} {point.wall_time:>9.1f}"
        )
    directory = Path(arguments.out) / spec.name
    directory.mkdir(parents=True, exist_ok=True)
    with open(directory / "rate_dependence.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=[field.name for field in dataclasses.fields(points[0])])
        writer.writeheader()
        for point in points:
            writer.writerow(dataclasses.asdict(point))
    print(f"table: {directory / 'rate_dependence.csv'}")
    print(f"plot: {plot_rate_dependence(points, directory / 'rate_dependence.png', study=spec.name)}")


if __name__ == "__main__":
    main()
