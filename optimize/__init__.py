"""The optimisation layer: campaign files, evaluating candidates, optimisers, the store and the
results of a campaign.

It imports ``gainbench.sim`` and ``gainbench.design``, nothing above them. The package itself
exports nothing (``__all__`` is empty): import from its modules, each of which lists its public
names in its own ``__all__``:

- ``spec``: campaign files, validated completely (``load_campaign``);
- ``evaluate``: certifying and simulating candidates, and ranking them;
- ``optimizers``: CMA-ES and differential evolution behind one ask/tell interface;
- ``parallel``: where evaluations run (this process, loky workers, a dask cluster);
- ``store``: the campaign's SQLite store, its versioned schema and migrations;
- ``certificates``: the certificates of a design in every bounds mode a report shows, stored with the campaign;
- ``lock``: one coordinator per output folder;
- ``interrupt``: Ctrl-C handled between generations;
- ``progress``: how a campaign reports what it is doing;
- ``export``: best designs written as design files;
- ``campaign``: running a campaign, resumable (``run_campaign``);
- ``results``: reading a campaign's results (``load_results``, ``summary_table``);
- ``tradeoffs``: a best design against its baseline on every axis, and comparisons in words.
"""

__all__: list[str] = []
