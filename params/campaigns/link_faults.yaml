# Companion flights on a faulty link: 20 ms +- 10 ms one-way delay and 10 % loss each way, beside the same
# flight on a clean link on the same virtual clock (the paced SITL, sitl.virtual_time). Target: 5 % band by
# 3.0 s on >= 95 % of seeds, no failsafe.
# flightctl campaign params/campaigns/link_faults.yaml   (docs/campaigns.md)
name: link_faults
kind: flight
seeds: 1001-1100
configs: [kf_sat]
link: [virtual, {latency_s: 0.02, jitter_s: 0.01, loss: 0.1}]
