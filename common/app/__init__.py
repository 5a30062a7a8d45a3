"""The one place that wires the packages into `oda`: the root CLI, `oda up`, the router,
certificates and access control. Only this package imports actors, learner and depthsvc.
"""
