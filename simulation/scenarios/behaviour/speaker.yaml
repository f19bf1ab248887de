# Reaction to a voice onset (rgs eval behaviour --live): two people take turns to speak, so each
# utterance starts while the robot looks at the other one. Cycles of 1 s, so the onsets fall at
# every phase of the perception's 1.5 s window.
name: behaviour-speaker
regularity: none
cycles: 12
cycle_s: 1.0
description: Alice and Bob at the table speak in turn.
people:
  - {id: alice, head: [1.30, 0.38, 0.10]}
  - {id: bob, head: [1.40, -0.42, 0.12]}
objects:
  - {id: book, label: blue book, position: [0.70, 0.05, -0.24], size_m: 0.12}
events:
  - {cycle: 2, actor: bob, action: speak, text: "excuse me robot", duration: 1}
  - {cycle: 5, actor: alice, action: speak, text: "over here please", duration: 1}
  - {cycle: 8, actor: bob, action: speak, text: "can you hear me", duration: 1}
  - {cycle: 10, actor: alice, action: speak, text: "hello there", duration: 1}
