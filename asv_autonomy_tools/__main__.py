import sys

from asv_autonomy_tools.cli import main

sys.exit(main())
