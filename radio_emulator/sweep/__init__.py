"""``rfloc sweep``: studies over a grid of simulator settings and seeds, on a local pool of
processes or a Dask cluster (``docs/design.md`` §6.4).

:mod:`.study` reads a study file into cells (``rfloc sim`` command lines), :mod:`.cell` runs one,
:mod:`.engines` runs many, :mod:`.table` keeps their rows and summary, :mod:`.figures` plots
them and :mod:`.cli` is the command.
"""
