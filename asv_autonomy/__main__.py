import sys

from asv_autonomy.cli import main

sys.exit(main())
