"""Sub-commands of ``auv-edge`` that live beside the subsystem they drive.

Each module here exposes ``register(sub)``: it adds one or more sub-parsers to the
``argparse`` sub-parser action ``sub`` and sets ``handler=<function(args) -> int>`` on each
with ``set_defaults``. ``edge.cli`` imports the modules listed in ``edge.cli.COMMAND_MODULES``
and dispatches on ``args.handler``; the error policy (EdgeError / OSError -> one line on
stderr, exit status 2) stays in ``edge.cli.main``.
"""
