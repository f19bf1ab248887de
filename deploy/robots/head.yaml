# Default RGS desktop head: 2-DoF coupled eyes + 3-DoF neck on Feetech STS3215 servos.
# Angles in degrees. Positive pitch turns DOWN (see common/geometry.py); yaw left-positive.
name: head
# eyes' (cyclopean) centre relative to the head's rotation centre, base frame at rest, metres
eye_offset_m: [0.08, 0.0, 0.10]
joints:
  eye_yaw:    {min_deg: -35, max_deg: 35, rest_deg: 0, max_velocity_deg_s: 600, max_accel_deg_s2: 40000,
               servo: {id: 1, zero_ticks: 2048, direction: 1}}
  eye_pitch:  {min_deg: -20, max_deg: 25, rest_deg: 0, max_velocity_deg_s: 600, max_accel_deg_s2: 40000,
               servo: {id: 2, zero_ticks: 2048, direction: -1}}
  head_yaw:   {min_deg: -70, max_deg: 70, rest_deg: 0, max_velocity_deg_s: 240, max_accel_deg_s2: 2400,
               servo: {id: 3, zero_ticks: 2048, direction: 1}}
  head_pitch: {min_deg: -30, max_deg: 40, rest_deg: 5, max_velocity_deg_s: 200, max_accel_deg_s2: 2000,
               servo: {id: 4, zero_ticks: 2048, direction: -1}}
  head_roll:  {min_deg: -20, max_deg: 20, rest_deg: 0, max_velocity_deg_s: 120, max_accel_deg_s2: 1200,
               servo: {id: 5, zero_ticks: 2048, direction: 1}}
# fixed RGB-D camera on the robot's base, below the head, tilted 10 degrees down
camera:
  position_m: [0.06, 0.0, -0.08]
  pitch_deg: 10
  width: 640
  height: 480
  fx: 520.0
  fy: 520.0
  cx: 320.0
  cy: 240.0
  depth_scale: 0.001
bus: {protocol: feetech, port: /dev/ttyUSB0, baudrate: 1000000}
