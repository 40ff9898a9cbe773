"""Parameter sweeps: the tuning studies of Sec. 4.1 (Figs. 4, 6, 7, 8) run in parallel on Dask.

What it holds, by concept:

=================  ========================================================================================
module             what
=================  ========================================================================================
``spec``           sweep spec files (grids, ranges, ties, laws; the shipped ones in ``maglev_bringup/sweeps``)
``points``         one point = one closed-loop run of the Sec. 4.1 procedure, its abort rule and its row
``table``          ``DIR/points.csv``: one row per point, flushed per row, resume by config hash
``engine``         Dask: the embedded LocalCluster, an existing scheduler, or serial; Ctrl-C
``progress``       the progress bar on stderr
``realisability``  the computation-time model behind Fig. 6's "unrealisable" (direct FIR vs recursion)
``figures``        Figs. 4, 6, 7, 8 as PNG files from a table
``claims``         the paper's claims about the tuning, judged on a table
``report``         ``DIR/report.md`` and ``DIR/report.html``
=================  ========================================================================================

What it may import: ``maglev_control``, ``maglev_plant_sim``, dask/distributed, matplotlib, yaml, numpy and,
of ``maglev_bringup``, ``errors`` (SweepError) and ``config``, ``scenarios``, ``offline.simulation`` and
``results.metrics`` (at the top of ``points.py``). The command ``maglev sweep`` is ``maglev_bringup.cli.sweep``.
Dask is imported only by ``engine`` when a sweep runs on it.
"""
