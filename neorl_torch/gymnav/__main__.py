"""``python -m neorl_torch.gymnav``: the Gymnasium state-space study (see its ``--help``)."""

import sys

from neorl_torch.gymnav.study import main

sys.exit(main())
