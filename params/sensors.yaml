# Sensor models of the simulator (docs/model.md §7). White Gaussian noise from a seeded generator, plus a constant bias.
# Frames: gyro and accelerometer in body FRD; attitude ZYX Euler; baro altitude up-positive; position NED.
gyro:          {noise_std: 0.02, bias: [0.0, 0.0, 0.0], rate_hz: 200.0}   # [rad/s]
accelerometer: {noise_std: 0.20, bias: [0.0, 0.0, 0.0], rate_hz: 200.0}   # specific force [m/s^2]
attitude:      {noise_std: 0.01, bias: [0.0, 0.0, 0.0], rate_hz: 200.0}   # roll, pitch, yaw [rad]
barometer:     {noise_std: 0.05, bias: [0.0],           rate_hz: 50.0}    # altitude h [m]
position:      {noise_std: 0.02, bias: [0.0, 0.0],      rate_hz: 50.0}    # north, east [m]
