"""The values a plan's settings choose among, named once in a module that imports nothing, so
that the command line's parser (``--objective``, ``onoff-cosim --help``) reads them without
loading the solvers; :mod:`.planning` checks its settings against them."""

__all__ = ["OBJECTIVES", "POLICIES"]

#: Update policies of Step 3: the multiple-update algorithm, one update, an update per measurement.
POLICIES = ("auto", "single", "all")

#: What Step 2 minimises: the paper's reduced objective (eq. 18, then the shift rule), or the
#: predicted closed-loop cost J + E[tail residual] with the nominal sequence chosen for it
#: (:func:`.closed_loop.closed_loop_schedule`).
OBJECTIVES = ("paper", "closed-loop")
