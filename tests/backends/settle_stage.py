"""A stage registered from outside the driver, as a user would write one: settle between pressurise and drive.

It holds the pressurise stage's loads with the drive off for ``duration`` s. The module imports only the driver
(and could import numpy), so the Yade backend can ship it into Yade's Python like the driver itself.
"""

from vppsim.engine import driver


@driver.register_stage
class SettleStage(driver.Stage):
    """Hold the loads, drive off, for ``duration`` s (sampled as the pressurise stage is)."""

    name = "settle"
    phases = ("hold",)
    parameters = {"duration": 0.005}

    def total_time(self, run):
        return run.options(self.name)["duration"]

    def begin(self, run):
        driver.after_fill_effects(run, drive=False)

    def begin_phase(self, run, phase):
        return driver.Segment(self.total_time(run), run.protocol["oscillate"]["sample_interval"] * 4)

    def end(self, run):
        return f"settled {self.total_time(run):.4g} s"
