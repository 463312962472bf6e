"""CARLA leaderboard entry point of the TLS-Assist wrapper agent (``TlsAssistAgent``, see
``tls_assist/integrations/agent.py`` and ``tls_assist/integrations/RUNBOOK.md``)::

    --agent=<tls-assist checkout>/tls_assist/integrations/entry/tls_assist_agent.py
    --agent-config=<wrapper .json/.yaml, or the wrapped agent's own config with TLS_ASSIST_AGENT set>

The leaderboard imports this file as a top-level module from its own folder; the tls-assist checkout is put on
``sys.path`` here when ``tls_assist`` is not importable already (no install needed inside the agent's
environment). Python 3.7 syntax.
"""

import os
import sys

try:
    import tls_assist  # noqa: F401
except ImportError:
    sys.path.append(os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))))

from tls_assist.integrations.agent import TlsAssistAgent, get_entry_point  # noqa: E402,F401
