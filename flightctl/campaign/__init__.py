"""Campaigns: Monte Carlo runs of the study or of lockstep flights on Dask, their results table, summary and
figures (``flightctl campaign``), and gain tuning over them (``flightctl tune``). docs/campaigns.md."""
