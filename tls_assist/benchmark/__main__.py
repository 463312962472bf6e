import sys

from tls_assist.benchmark.cli import main

sys.exit(main())
