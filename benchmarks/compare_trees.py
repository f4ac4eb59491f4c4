"""Engine throughput of two source trees, side by side, window by window.

    python benchmarks/compare_trees.py OLD_TREE NEW_TREE [--rounds 12] [--steps 1000] [--entries table1-drive:2,...]
        [--pause 0.3]

Each tree runs in a long-lived process of its own (``PYTHONPATH`` = the tree) that builds the bench entries
once — the column and the Table-1 drive, on 1 and 2 threads (vppsim/bench.py) — and then times one window of
``--steps`` steps of an entry whenever it is told to, every window from a copy of the same state. The driver
alternates the two processes window by window (which goes first swaps every round), so both trees sample the same
spells of a noisy machine: on the 2-core AMD EPYC of sessions 5-6 one window varies by up to 40 % from minute to
minute, and two runs of ``vppsim bench`` one after the other compare spells, not trees. Reported per entry: each
tree's best rate and the median and quartiles of the paired ratios new/old (rate), which a slow spell cannot bias.
Between windows the driver waits ``--pause`` seconds: threads that one process's window leaves spinning must not
run beside the other's next window (a tree that calls ``np.dot`` over more than 10 000 elements, as trees before
8b0e7a8 did, leaves OpenBLAS's threads spinning for about 0.1 s after each window, and the other tree's two-thread
window after it ran at about 0.8x its rate).

A tree needs a vppsim/bench.py with ``settled_column``, ``column_simulation`` and ``table1_drive`` (for an older
tree, copy this tree's bench.py into it, and for one older than the table1-drive scene its npz and
neighbours.history_pairs too).
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

#: (scene, threads) of every entry, in the order the driver asks for them
ENTRIES: tuple[tuple[str, int], ...] = (("column", 1), ("column", 2), ("table1-drive", 1), ("table1-drive", 2))


def serve(steps: int, entries: tuple[tuple[str, int], ...]) -> None:
    """The per-tree process: build every entry, say ``ready N...`` (particle counts), then answer each line
    ``k`` on stdin with the wall time [s] of one window of entry k."""
    from vppsim import bench

    tree = Path(os.environ["PYTHONPATH"])
    if not Path(bench.__file__).resolve().is_relative_to(tree):
        raise RuntimeError(f"imported {bench.__file__}, not the tree {tree}")
    if any(name == "column" for name, _ in entries):
        settled = bench.settled_column()
    simulations = []
    for name, threads in entries:
        sim = bench.column_simulation(settled, threads) if name == "column" else bench.table1_drive(threads)
        copy.deepcopy(sim).advance(50)  # compiled and warm before the first timed window
        simulations.append(sim)
    print("ready", *(sim.bodies.radius.shape[0] for sim in simulations), flush=True)
    for line in sys.stdin:
        sim = copy.deepcopy(simulations[int(line)])
        start = time.perf_counter()
        sim.advance(steps)
        print(time.perf_counter() - start, flush=True)


def compare(
    old_tree: Path, new_tree: Path, rounds: int, steps: int, entries: tuple[tuple[str, int], ...] = ENTRIES,
    pause: float = 0.3,
) -> list[dict]:
    """Run both servers and alternate their windows; per entry, the best rates and the paired ratios."""
    servers = {}
    for label, tree in (("old", old_tree), ("new", new_tree)):
        servers[label] = subprocess.Popen(
            [
                sys.executable, str(Path(__file__).resolve()), "--serve", "--steps", str(steps),
                "--entries", ",".join(f"{name}:{threads}" for name, threads in entries),
            ],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd="/",
            env=dict(os.environ, PYTHONPATH=str(tree.resolve())),
        )
    particles = {}
    for label, server in servers.items():
        words = server.stdout.readline().split()
        if not words or words[0] != "ready":
            raise RuntimeError(f"the {label} tree's bench process did not start (see its error above)")
        particles[label] = [int(word) for word in words[1:]]
    walls = {(label, k): [] for label in servers for k in range(len(entries))}
    for round_index in range(rounds):
        order = ("old", "new") if round_index % 2 == 0 else ("new", "old")
        for k in range(len(entries)):
            for label in order:
                time.sleep(pause)
                servers[label].stdin.write(f"{k}\n")
                servers[label].stdin.flush()
                walls[(label, k)].append(float(servers[label].stdout.readline()))
    for server in servers.values():
        server.stdin.close()
        server.wait()
    rows = []
    for k, (scene, threads) in enumerate(entries):
        old, new = walls[("old", k)], walls[("new", k)]
        ratios = [o / n for o, n in zip(old, new)]  # rate new / rate old, window by window
        quartiles = statistics.quantiles(ratios, n=4)
        rows.append({
            "scene": scene, "threads": threads,
            "old_rate": particles["old"][k] * steps / min(old), "new_rate": particles["new"][k] * steps / min(new),
            "median_ratio": statistics.median(ratios), "lower_quartile": quartiles[0], "upper_quartile": quartiles[2],
        })
    return rows


def _entries(text: str) -> tuple[tuple[str, int], ...]:
    """``column:1,table1-drive:2`` -> (("column", 1), ("table1-drive", 2))."""
    entries = []
    for item in text.split(","):
        name, _, threads = item.partition(":")
        if (name, int(threads or 0)) not in ENTRIES:
            raise argparse.ArgumentTypeError(f"{item!r}: choose from {', '.join(f'{n}:{t}' for n, t in ENTRIES)}")
        entries.append((name, int(threads)))
    return tuple(entries)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old_tree", type=Path, nargs="?")
    parser.add_argument("new_tree", type=Path, nargs="?")
    parser.add_argument("--rounds", type=int, default=12, help="windows per entry and tree")
    parser.add_argument("--steps", type=int, default=1000, help="steps per window")
    parser.add_argument(
        "--entries", type=_entries, default=ENTRIES,
        help="scene:threads, comma-separated (default: column and table1-drive on 1 and 2 threads)",
    )
    parser.add_argument("--pause", type=float, default=0.3, help="seconds between windows")
    parser.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.serve:
        serve(arguments.steps, arguments.entries)
        return
    if arguments.old_tree is None or arguments.new_tree is None:
        parser.error("give the old and the new tree")
    rows = compare(
        arguments.old_tree, arguments.new_tree, arguments.rounds, arguments.steps, arguments.entries, arguments.pause
    )
    for row in rows:
        print(
            f"{row['scene']:<13} {row['threads']} thread(s): old {row['old_rate']:.3g}, new {row['new_rate']:.3g} "
            f"particle-steps/s (best windows); new/old median {row['median_ratio']:.2f} "
            f"(quartiles {row['lower_quartile']:.2f}-{row['upper_quartile']:.2f})"
        )


if __name__ == "__main__":
    main()
