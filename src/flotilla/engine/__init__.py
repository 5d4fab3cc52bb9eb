"""The one engine: what is not an equation of the paper (state layout, step composition,
loop, monitors). The equations themselves live in the modules of their blocks
(:mod:`flotilla.vehicles`, :mod:`flotilla.formation`, :mod:`flotilla.control`,
:mod:`flotilla.learning`), which the step composes; see docs/engine.md.

Imports run one way: cli/report/batch -> results -> engine -> equation modules -> vmath.
"""
