"""Measuring recorded flights (issue 21): the recorded-session format (``format.py``), sessions written from
the simulator with the truth (``simulate.py``), the evaluation's measurement chain run on a session step by
step (``chain.py``), the COTM report (``report.py``), a stateful per-step API for flight software
(``session.py``) and its HTTP server (``server.py``).  CLI: ``depoint simulate | measure | serve``."""
