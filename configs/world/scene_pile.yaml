# Evaluation scenes, pile: 5 objects dropped in random stable poses onto each other and the table.
layout: pile
num_objects: 5
object_split: novel
workspace_center_m: [0.0, 0.0]
pile_spread: 0.6
pile_candidates: 6
