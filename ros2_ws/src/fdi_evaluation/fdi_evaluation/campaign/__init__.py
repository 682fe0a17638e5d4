"""Fault-injection campaigns: a grid of closed-loop runs on Dask, a table and its summary.

``spec`` reads and expands a spec, ``engine.run_one`` is one run, ``store`` the journal
and the Parquet table, ``summary`` the tables and figures, ``command`` the executable.
"""
