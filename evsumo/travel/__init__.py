"""Travel models: the only seam between the paper's teleport mode and SUMO co-simulation."""
