"""Studies and the demo: plans of training and evaluation stages, their runner, cost ledger and summaries.

- :mod:`~safemap_geo.study.plan`: a study file (``conf/study/``) as stages;
- :mod:`~safemap_geo.study.runner`: stages in dependency order, resumable, SIGTERM-safe;
- :mod:`~safemap_geo.study.ledger`: the wall and CPU time each stage process spent;
- :mod:`~safemap_geo.study.summary`: paired comparisons over seeds and scenes, each stage's state;
- :mod:`~safemap_geo.study.demo`: the demo's plan (``conf/demo.yaml``).
"""
