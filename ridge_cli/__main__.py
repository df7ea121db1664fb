import sys

from ridge_cli.main import main

sys.exit(main())
