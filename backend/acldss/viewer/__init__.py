"""The 3D viewer (viser): a plan's knee, its ligaments coloured by strain, the candidates' tunnel sites."""
