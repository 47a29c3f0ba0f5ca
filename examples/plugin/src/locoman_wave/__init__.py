"""An example locoman plugin: the `wave` stage type and the `hand_above` predicate.

`locoman_wave.language` registers their parameter models (imported by every locoman command);
`locoman_wave.execution` binds the controller program and the predicate's function (imported
when a task runs). See docs/extending.md.
"""
