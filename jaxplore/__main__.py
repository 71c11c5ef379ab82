import sys

from jaxplore.cli import main

sys.exit(main())
