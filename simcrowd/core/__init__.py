"""What every subsystem shares: the data types and protocols that flow between the parts, errors,
options and plugin registries, the clocks, tables, paths, statistics and the numeric kernels' pin.

Imports nothing on its own: ``simcrowd.core.kernels`` must be the first module that loads numpy.
"""
