"""The companion's pure core: no sockets, no clocks, no files.

:mod:`companion.core.step` is the one control step; :mod:`companion.core.phases`
the phase machine that decides when it runs.
"""
