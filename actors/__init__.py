"""The actor side of oda: the process that flies and publishes experience (this package),
the simulator it flies (`sim/`), the avoidance layers over a policy (`avoid/`) and the
validation flights (`eval/`).
"""
