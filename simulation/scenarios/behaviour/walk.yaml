# Pursuit of a walking person (rgs eval behaviour --live): the only person at the table, 1.5 m
# ahead, walks sideways at 0.5 m/s, stops, and walks back, while the robot looks at her.
name: behaviour-walk
regularity: none
cycles: 11
cycle_s: 1.0
description: Alice, alone 1.5 m ahead, walks across in front of the robot and back.
people:
  - {id: alice, head: [1.50, 0.45, 0.10]}
objects:
  - {id: cup, label: red cup, position: [0.65, -0.10, -0.25], size_m: 0.10}
events:
  - {cycle: 3, actor: alice, action: move, to: [1.50, -0.45, 0.10], speed_mps: 0.5}
  - {cycle: 7, actor: alice, action: move, to: [1.50, 0.45, 0.10], speed_mps: 0.5}
