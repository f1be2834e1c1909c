# The nominal targets on 1,000 seeds: paper-level noise, no wind, the nominal mass; both Kalman-filtered laws.
# flightctl campaign params/campaigns/nominal.yaml   (docs/campaigns.md)
name: nominal
kind: study
seeds: 1001-2000            # seeds no tuning saw (flightctl tune trains on 1-200 and validates on 201-400)
configs: [kf_sat, kf_sta]
wind: none
mass_scale: 1.0
noise_scale: 1.0
duration_s: 10.0              # the metrics window ends at 10 s: the landing after it is not measured
