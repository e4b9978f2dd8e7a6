"""The in-silico user study: simulated participants untangle ropes in MuJoCo under the assistance modes.

* :mod:`~assistdlo.study.design`: design TOML -> trials (participants, counterbalanced modes, ropes, seeds);
* :mod:`~assistdlo.study.layout`: seeded start layouts with 1-3 crossings; the crossing count (success);
* :mod:`~assistdlo.study.skill`: per-participant skills from group distributions; per-mode assumptions;
* :mod:`~assistdlo.study.operator`: the planning operator (sees, plans, grasps, carries, checks, retries);
* :mod:`~assistdlo.study.oracle`: ``oracle`` perception (ground truth + noise + FoV cropping as frames);
* :mod:`~assistdlo.study.trial`: one trial through the online runner, recorded;
* :mod:`~assistdlo.study.simulate`: a whole design, resumable, on workers or Dask;
* :mod:`~assistdlo.study.report`: replay -> trials -> stats, plus the in-silico tables and figures.

Results are simulated participants under stated assumptions (docs/insilico/README.md).
"""
