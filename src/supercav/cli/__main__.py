import sys

from supercav.cli import main

sys.exit(main())
