"""Export the controllers as dependency-free C99 for a flight computer (``risefly export``).

:mod:`.layout` maps each controller's values to C struct fields, :mod:`.generator` renders the
files, :mod:`.exporter` writes a scenario's controllers and reference model, :mod:`.binding`
compiles and steps the C from Python, :mod:`.verify` replays a run through kernel and C.
"""
