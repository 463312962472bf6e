"""``python -m tls_assist.evaluation`` = ``tls-assist eval``."""

import sys

from tls_assist.evaluation.cli import main

sys.exit(main())
