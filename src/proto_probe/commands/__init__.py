"""One module per CLI subcommand: ``HELP``, ``configure(parser)`` and ``run(args) -> exit code``.

Modules here are leaves: they parse options, call the core, print.  Heavy imports (mcap,
scapy, asyncio servers) happen inside ``run`` so that ``proto-probe --help`` stays fast.
"""
