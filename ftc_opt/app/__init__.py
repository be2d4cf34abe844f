"""The application layer: what runs the library, never imported by it.

* :mod:`.methods`: the registry of named methods (``osf``, ``hqp_gfs``, ``mpc_gfs``, ...): the
  only place a method's name, factory, colour and default membership live.
* :mod:`.experiments`: the paper's experiments as scripted episodes and their result files.
* :mod:`.campaign`: fault campaigns run serially or on Ray, and their summaries.
* :mod:`.report`, :mod:`.figures`: tables and figures written into ``docs/`` and ``results/``.
* :mod:`.bench`: solver and tick timing benchmarks.
* :mod:`.provenance`: the commit and dirty flag stamped on every result file.
* :mod:`.cli`: the ``ftc-opt`` command.
"""
