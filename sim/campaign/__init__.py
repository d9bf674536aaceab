"""Impact campaigns: many runs of one base scene, one results table, the field's plots.

``planetsim sweep SWEEP.toml --out DIR`` runs every point of a sweep file (sweepfile.py),
each as its own run folder under ``DIR/runs/`` (the ``planetsim run`` command in a child
process, so a point may itself be an MPI run), on a Dask distributed cluster (engine.py):
an in-process LocalCluster by default, or any running scheduler.  A worker's tasks
(tasks.py) prepare the bodies once per distinct pair (the settling cache), run or resume
each point, and analyse its last snapshot into one row of ``DIR/results.parquet``
(table.py).  ``planetsim sweep-report DIR`` draws the plots and fits Leinhardt & Stewart's
(2012) scaling law to the table (scaling.py, report.py).

The folder of a sweep::

    DIR/sweep.json           the sweep: its file, base scene, settings and points
    DIR/runs/pNNN/           one run folder per point (run.json, snapshots, statistics.csv)
    DIR/rows/pNNN.json       the point's row of the table, once it is finished or failed
    DIR/logs/pNNN.log        what the point's commands printed
    DIR/results.parquet      the table (and results.csv), rewritten as rows arrive
    DIR/report/              sweep-report: index.md, the PNGs and fit.json
"""
