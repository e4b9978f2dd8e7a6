"""Study analysis (trial logs -> models -> tables and figures) and rope calibration.

A component of rank 1 (docs/architecture.md): it imports only the base layer and its own
package (nothing from perception, assist, loop, io, replay, sim or online), reading trial
tables and replay summaries as data. Its parameter sections live in
:mod:`assistdlo.analysis.params`; each module takes the section (or the scalars) it uses.
"""
