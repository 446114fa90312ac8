"""Flying the trail: the runner (modules at their own rates on one clock), the virtual safety pilot and the
autonomy metric, flight reports (summary, top-down plot, onboard video, MCAP log) and the paper's experiments.

- ``runner``: a small scheduler of periodic tasks with explicit timestamps, simulated (lockstep) or real time.
- ``bus``: topics of ``trailnav.messages`` records; every published message can be logged.
- ``safety``: the virtual safety pilot that overrides like a human would, and the autonomy metric.
- ``simflight``: one closed-loop flight in the simulator, writing a run folder.
- ``report``, ``plots``, ``video``, ``mcaplog``: what a flight writes.
- ``experiments``: disturbance recovery, Table I, the 1 km flight.
"""
