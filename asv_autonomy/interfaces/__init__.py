"""The wire contract in Python: message codecs and schemas (``wire``), Zenoh key expressions
(``keys``), signed operator requests (``command_auth``) and loopback session settings
(``zenoh_util``).  The node, the monitor, the feeds and the simulator all depend on this, not on
each other; the language-neutral contract is the top-level ``interfaces/`` folder."""
