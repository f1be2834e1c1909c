# A tiny campaign that runs in seconds (8 runs; the tests use one like it).
# flightctl campaign params/campaigns/smoke.yaml --workers 2
name: smoke
kind: study
seeds: 1-4
configs: [kf_sat]
wind: [none, "gust:4"]
duration_s: 10.0
