"""`cornet sweep`: Monte-Carlo and grid studies of a scenario, run on Dask (docs/studies.md).

- `study`: the study file, checked and expanded into jobs (pure functions, no I/O but reading);
- `jobs`: one job, exactly as `cornet simulate` / `cornet certify` computes it, and its metrics;
- `run`: the jobs on a Dask cluster (or one after another in this process), resumable;
- `results`: the tidy table, the summary with confidence intervals, the figures;
- `sweep_cmd`: the command line.
"""
