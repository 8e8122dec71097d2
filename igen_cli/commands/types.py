"""Click parameter types shared by the commands."""

import math

import click


class FiniteRange(click.FloatRange):
    """``click.FloatRange`` that also refuses NaN and infinities (FloatRange lets NaN through,
    since every comparison with NaN is false)."""

    def convert(self, value, param, ctx):
        rv = super().convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number in the range {self._describe_range()}.", param, ctx)
        return rv
