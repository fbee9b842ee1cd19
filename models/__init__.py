"""What the world is: body parameters, the reduced LIP + flywheel model, the humanoid."""
