# Reaction to a newcomer (rgs eval behaviour --live): people walk in one after another while the
# robot looks at someone else. Cycles of 1 s, so the entrances fall at every phase of the
# perception's 1.5 s window.
name: behaviour-newcomer
regularity: none
cycles: 11
cycle_s: 1.0
description: Alice sits at the table; Bob walks in, later Carol.
people:
  - {id: alice, head: [1.30, 0.40, 0.10]}
  - {id: bob, head: [1.40, -0.45, 0.12], present_from: 2}
  - {id: carol, head: [1.60, 0.02, 0.20], present_from: 7}
objects:
  - {id: cup, label: red cup, position: [0.65, -0.10, -0.25], size_m: 0.10}
events: []
