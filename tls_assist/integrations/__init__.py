"""Thin adapters between the tls-assist core and driving agents; the core itself never imports CARLA or an agent.

Modules (``*`` = Python 3.7 syntax, standard library + numpy only, so it also runs inside LMDrive's and BEVDriver's
own Python 3.8 environments, where the core's dependencies may not install):

- ``settings`` *   the environment switches (one table: name, default, meaning) and the ablation modes
- ``client`` *     client of ``tls-assist serve`` (timeout, "no message" fallback, logged once)
- ``engine`` *     per-tick runner shared by all adapters: every k-th tick, time budget, counters, held notice
- ``sensors`` *    the camera rig as leaderboard sensor specs; merging them into another agent's ``sensors()``
- ``lmdrive`` *    drop-in for LMDrive's ``InstructionPlanner.traffic_notice(tick_data)``
- ``bevdriver`` *  appends the notice to BEVDriver's text input within its 64-token budget
- ``agent`` *      ``TlsAssistAgent``: wraps any leaderboard ``AutonomousAgent``
- ``core_bridge``  the core side (Python 3.11): pipeline per mode, notice records (used in process and by the service)
- ``service``      ``tls-assist serve`` (``serve_main``): one pipeline per client session, JSON over HTTP
- ``entry/``       the files to give the leaderboard as ``--agent`` (see RUNBOOK.md)

Nothing is imported here, so importing one adapter never pulls in the core.
"""
