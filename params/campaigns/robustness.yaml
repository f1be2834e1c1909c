# The robustness set: a 4 m/s north-east gust (6-8 s), a vehicle 20 % lighter and 20 % heavier than the
# controller believes, and the sensors' noise doubled. Target: 5 % band by 3.0 s on >= 99 % of seeds.
# flightctl campaign params/campaigns/robustness.yaml   (docs/campaigns.md)
name: robustness
kind: study
seeds: 1001-2000
configs: [kf_sat]
wind: [none, "gust:4"]
mass_scale: [0.8, 1.0, 1.2]
noise_scale: [1.0, 2.0]
duration_s: 10.0              # the metrics window ends at 10 s: the landing after it is not measured
