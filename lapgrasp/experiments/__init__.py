"""The experiments lapgrasp ships, written on the package's public API.

- :mod:`~lapgrasp.experiments.paper`: the paper's Section 5 (Figs. 6-9, the table and its claims), ``lapgrasp paper``;
- :mod:`~lapgrasp.experiments.compare`: every law on the Section 5 plant, the grasper and a UR5, ``lapgrasp compare``;
- :mod:`~lapgrasp.experiments.compare_payload`: a grasped payload against the adaptive law, ``--plant payload``;
- :mod:`~lapgrasp.experiments.compare_trocar`: joint space against task space through a trocar,
  ``--plant panda-trocar``;
- :mod:`~lapgrasp.experiments.report`: the report of a gain study's table, ``lapgrasp report``.
"""
