# Mission profiles: a start, a heading and timed segments. Positions NED [m] (down = -altitude).
default: paper
profiles:
  paper:                           # docs/model.md §9: 1 m north, 1 m east, 1 m up; hover; land at 0.25 m/s
    heading_deg: 90.0              # psi_d, 0 = North, 90 = East [deg]
    start_ned_m: [0.0, 0.0, 0.0]
    duration_s: 16.0
    metrics_window_s: [0.0, 10.0]  # metrics over this window; steady state over its last 4 s [s]
    segments:
      - {kind: goto, end_s: 10.0, target_ned_m: [1.0, 1.0, -1.0], smooth_s: 2.4}
      - {kind: land, end_s: 16.0, descent_rate_m_s: 0.25, idle_below_m: 0.05}
  short:                           # a 10 s hop for recorded test flights: 0.5 m north and east, 1 m up; land
    heading_deg: 90.0
    start_ned_m: [0.0, 0.0, 0.0]
    duration_s: 10.0
    metrics_window_s: [0.0, 5.0]
    segments:
      - {kind: goto, end_s: 5.0, target_ned_m: [0.5, 0.5, -1.0], smooth_s: 2.0}
      - {kind: land, end_s: 10.0, descent_rate_m_s: 0.25, idle_below_m: 0.05}
