# Robot head board: router + capture + actuator. Start with deploy/board.sh.
bus:
  robot: head
  mode: client
  connect: [tcp/127.0.0.1:7447]
  user: board
  password_file: deploy/zenoh/board.password
capture:
  source: realsense
  # what crosses the link to the PC: JPEG colour + lossless 16-bit PNG depth at half resolution
  # (≈ 14 Mbit/s at 640x480, 15 fps, against ≈ 80 Mbit/s raw)
  depth_encoding: png16
  depth_decimation: 2
actuator:
  backend: feetech
  port: /dev/ttyUSB0
