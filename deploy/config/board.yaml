# Robot head board: router + capture + actuator. Start with deploy/board.sh.
bus:
  robot: head
  mode: client
  connect: [tcp/127.0.0.1:7447]
  user: board
  password_file: deploy/zenoh/board.password
capture:
  source: realsense
actuator:
  backend: feetech
  port: /dev/ttyUSB0
