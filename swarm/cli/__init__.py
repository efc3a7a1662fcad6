"""The application layer of :mod:`swarm`: the command line, its options, the paper's reproduction and the plots.

It sits above the model: these modules import the model (:mod:`swarm.params`, :mod:`swarm.world`,
:mod:`swarm.montecarlo`, ...), and nothing in the model imports them (``tests/test_layers.py`` checks it), so
that ``import swarm`` loads no ``argparse``.

- :mod:`swarm.cli.dispatch`: the ``swarm-search`` dispatcher (one parser; the installed packages contribute
  its subcommands by entry points), also ``python -m swarm.cli``;
- :mod:`swarm.cli.commands`: the model's commands ``reproduce``, ``run``, ``mc``, and what the other packages'
  commands share with them;
- :mod:`swarm.cli.options`: the options every command shares (the model's parameters, the policy's, the
  checks of files and of memory);
- :mod:`swarm.cli.reproduce`: the paper's figures and numbers (``swarm-search reproduce``);
- :mod:`swarm.cli.plots`: the figures.
"""
