"""`python -m catwalk_jax.evaluate ...`: runner_cli.py; with `protocol=` a fixed protocol
(robustness_cli.py for protocol=robustness, scorecard_cli.py for the others;
-h with a protocol prints that protocol's keys)."""

import sys

argv = sys.argv[1:]
if "protocol=robustness" in argv:
    from catwalk_jax.evaluate.robustness_cli import main
elif any(a.startswith("protocol=") for a in argv):
    from catwalk_jax.evaluate.scorecard_cli import main
else:
    from catwalk_jax.evaluate.runner_cli import main
sys.exit(main(argv))
