"""The report layer: PDF reports of campaigns and design comparisons, drawn with matplotlib's
object API only.

It imports the layers below it (``sim``, ``design``, ``optimize``), never the command line. The
package itself exports nothing (``__all__`` is empty): import from its modules, each of which
lists its public names in its own ``__all__``:

- ``layout``: pages, and text and tables that flow onto continuation pages;
- ``figures``: the plots (Figure 1, convergence, robustness, rate sweep, Pareto front);
- ``tube``: the validated transient's enclosure tube over simulated runs;
- ``analysis``: what a report says about a design (its run, certificates, robustness);
- ``campaign_report``: the campaign report, one function per page;
- ``compare``: designs side by side (``gainbench compare``).
"""

__all__: list[str] = []
