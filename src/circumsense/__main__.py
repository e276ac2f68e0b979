import sys

from circumsense.cli import main

sys.exit(main())
