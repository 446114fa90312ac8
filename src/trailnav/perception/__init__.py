"""Perception modules: trail (TrailNet), and later objects, odometry, obstacles.

``trailnav.perception.trail.preprocess`` is redtail's exact input preprocessing.
"""
