# PC: its own router, connected to the board's router with these bus settings (the PC's
# services join the PC's router on loopback), perception, memory, reasoner, motion.
# Replace BOARD_IP with the board's address. Start with deploy/pc.sh.
bus:
  robot: head
  mode: client
  connect: [tcp/BOARD_IP:7447]
  user: pc
  password_file: deploy/zenoh/pc.password
reasoner:
  # OpenAI-compatible VLM; leave unset to use the embedded rule reasoner
  # base_url: http://127.0.0.1:8000/v1
  # model: Qwen2-VL-7B-Instruct
