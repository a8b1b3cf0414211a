"""Pictures people would rather look at than read: trajectories on images, BEV scenes, curves."""
