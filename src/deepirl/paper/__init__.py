"""The paper's study: everything Wulfmeier et al.'s experiments need beyond the library itself.

* :mod:`deepirl.paper.benchmarks` — the benchmark worlds (Objectworld, Binaryworld) and their registry;
* :mod:`deepirl.paper.protocol` — one protocol run: a world, its expert's demonstrations, a fit, the
  scores on the training and transfer worlds;
* :mod:`deepirl.paper.recommended` — the settings measured best per benchmark feature kind, read from
  ``recommended.json`` (each value with where it was measured), and :func:`study_configs`, the configs
  every method runs with in the study;
* :mod:`deepirl.paper.records` — how a config is written into the sweep's records, so that the stored
  results keep their fingerprints;
* :mod:`deepirl.paper.reproduce` — the sweep (``deepirl reproduce``) and its report.

The library below (MDPs, planners, the trainer, the baselines, the own-data package) never imports
this package (tests/test_structure.py checks it); the command line and the top-level ``deepirl``
package sit above both.
"""
