"""Graphs of node processes, conducted: ``blimp-snn sim``, ``check --live`` and ``replay``.

:mod:`.conductor` is the one conductor (start, wait until matched, unpause, fly, stop, and
the record-only signal handling); :mod:`.loop`, :mod:`.check` and :mod:`.replay` are the
three commands built on it. The nodes (``blimp_snn_ros.nodes``) never import this package.
"""
