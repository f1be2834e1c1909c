# Lockstep companion flights against the bundled SITL (the same code as `flightctl --in-process`), per seed.
# flightctl campaign params/campaigns/flights.yaml   (docs/campaigns.md)
name: flights
kind: flight
seeds: 1-50
configs: [kf_sat]
wind: [none, "gust:4"]
