# Everything on one machine with the simulated head (no hardware needed).
bus:
  robot: head
  mode: client
  connect: [tcp/127.0.0.1:7447]
capture:
  source: scenario
actuator:
  backend: sim
