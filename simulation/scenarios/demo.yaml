# Default scene of the capture node's scenario source: two people at a table with two objects.
name: demo-two-people
regularity: H1
cycles: 10
description: Alice greets the robot, Bob walks in, Alice points at the red cup and asks about it.
people:
  - {id: alice, head: [1.25, 0.32, 0.12]}
  - {id: bob, head: [1.35, -0.38, 0.14], present_from: 3}
objects:
  - {id: cup, label: red cup, position: [0.65, -0.12, -0.25], size_m: 0.10}
  - {id: book, label: blue book, position: [0.70, 0.22, -0.24], size_m: 0.12}
events:
  - {cycle: 1, actor: alice, action: speak, text: "hello robot", duration: 1}
  - {cycle: 3, actor: bob, action: wave, duration: 1}
  - {cycle: 5, actor: alice, action: point, target: cup, duration: 2}
  - {cycle: 5, actor: alice, action: speak, text: "look at the red cup", duration: 2}
  - {cycle: 8, actor: bob, action: look, target: book, duration: 2}
expect: {t0: 5, target: cup}
