"""vppsim.fit: fit a study to a measured loop (``vppsim calibrate``, Optuna) and rank what moves the loop
(``vppsim sensitivity``, SALib's Morris method), both running their trials through the sweep machinery.

Library entry points: :func:`~vppsim.fit.calibrate.calibrate`, :func:`~vppsim.fit.sensitivity.morris_sensitivity`;
the objective is :func:`~vppsim.fit.distance.loop_distance`. The Typer commands are in :mod:`vppsim.fit.commands`.
"""
