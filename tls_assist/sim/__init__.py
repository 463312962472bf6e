"""Closed-loop test bed: MetaDrive routes with placed traffic lights and signs, notice-driven agents, leaderboard
scores. The pure parts (``scoring``, ``driver``, ``routes``, ``textures``) need no simulator; ``world`` and
``runner`` need MetaDrive, set up by ``tls-assist sim setup`` (``install``)."""
