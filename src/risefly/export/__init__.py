"""Export the controllers as dependency-free C99 for a flight computer (``risefly export``).

:mod:`.translate` turns a controller's numba kernel into the C of its step, :mod:`.layout` derives
the C structs from its declared layouts, :mod:`.generator` renders a controller's files,
:mod:`.refmodel` the reference model's, :mod:`.exporter` writes a scenario's and verifies them,
:mod:`.binding` compiles and steps the C from Python, :mod:`.verify` replays a run through kernel
and C, :mod:`.target` cross-compiles for a Cortex-M4 and measures the result.
"""
