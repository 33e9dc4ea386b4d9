"""rllib-depoint: UAV-borne de-pointing measurement of COTM antennas with multi-agent GRU-TD3 on Ray RLlib.

Units: every public angle is in degrees and every gain or power in dB; names say so (``_deg``, ``_db``).
"""

__version__ = "0.1.0"
