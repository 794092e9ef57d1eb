import sys

from lesioncurv.cli import main

sys.exit(main())
