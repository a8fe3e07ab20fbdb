"""``python -m agents.train``: the command (:func:`agents.train.run.main`)."""

import signal
import sys

try:  # the libraries load for seconds: a Ctrl-C meanwhile ends the command in one line, not a traceback
    from agents.train.run import main
except KeyboardInterrupt:
    print("stopped by SIGINT while the libraries loaded: nothing was written", file=sys.stderr)
    raise SystemExit(128 + signal.SIGINT) from None

main()
