"""vppsim.accuracy: what accuracy costs in time — a study on a ladder of fidelity, its table and cost frontier.

``accuracy_study(spec, axis)`` runs the ladder and returns an :class:`AccuracyTable`; ``plot_cost_frontier``
(in :mod:`vppsim.accuracy.plotting`, the only module here importing matplotlib) draws error against wall
time; :mod:`vppsim.accuracy.command` holds the ``vppsim accuracy`` Typer command.
"""

from vppsim.accuracy.ladders import AXES, AXIS_FIELDS, DEFAULT_LADDERS, Rung, build_ladder
from vppsim.accuracy.study import AccuracyRow, AccuracyTable, accuracy_study, spec_with

__all__ = [
    "AXES",
    "AXIS_FIELDS",
    "DEFAULT_LADDERS",
    "AccuracyRow",
    "AccuracyTable",
    "Rung",
    "accuracy_study",
    "build_ladder",
    "spec_with",
]
