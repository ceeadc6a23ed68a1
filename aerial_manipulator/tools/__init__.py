"""User programs: the main job, scenario reproduction, figures from bags, design maps, a fleet,
and the generators of the docs' tables."""
