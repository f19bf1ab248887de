"""RGS services: perception, memory, reasoner, motion, actuator (one package each)."""
