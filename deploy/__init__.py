"""Deployment files of RGS, shipped as package data so an installed ``rgs`` finds them:
robot model files (``robots/<name>.yaml``), per-machine configs (``config/``), Zenoh router
configs (``zenoh/``) and the launch scripts (``*.sh``)."""
