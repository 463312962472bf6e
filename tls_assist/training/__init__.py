"""Training-data builders and the training entry point of the tls-assist detector.

``lamp_state``, ``compose`` and ``dataset`` need only numpy / OpenCV / yaml; ``train`` imports torch and
Ultralytics (AGPL-3.0) inside its functions and runs in the training venv.
"""
