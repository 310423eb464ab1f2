"""The statistics leaf: per-episode metrics, their intervals and the one table of metric names,
units, scales, formats and directions (``metrics``, ``METRICS``), and the paired tests, power
and multiplicity corrections (``power``). Pure numpy, below every other layer, so that the
evaluation, the training-time evaluation, the loggers and the sweep reports read the same
definitions."""
