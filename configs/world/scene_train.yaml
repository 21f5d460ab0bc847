# Training scenes: Poisson(4) + 1 seen objects (VGN/GIGA data generation), piled.
layout: pile
num_objects: null
poisson_lambda: 4.0
object_split: seen
workspace_center_m: [0.0, 0.0]
