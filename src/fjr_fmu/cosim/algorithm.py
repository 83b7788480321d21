"""How and in which order the slaves step (libcosim's algorithm role).

- Gauss-Seidel steps the FMUs one after the other, each seeing the outputs
  its sources have just produced. The order is a topological order of the
  direct-feedthrough graph (B after A when an input of B fed by A reaches an
  output of B directly, per B's ModelStructure); where that leaves freedom,
  as in a loop where no output depends directly on an input, the order in
  which the SSD lists the components. A cycle of direct feedthrough is an
  algebraic loop: an error naming the components.
- Jacobi steps all FMUs on the values of the previous communication point.

An algorithm's ``step`` drives the execution's per-slave calls
(``feed``, ``do_step``, ``read``) for one communication step.
"""

from __future__ import annotations

from .errors import MasterError


class GaussSeidel:
    name = "gauss-seidel"

    def __init__(self, slaves, links):
        self.order = gauss_seidel_order(slaves, links)

    def step(self, x, t: float, t1: float, h: float) -> None:
        for i in self.order:
            x.feed(i, t)
            x.do_step(i, t, h)
            x.read(i, t1)


class Jacobi:
    name = "jacobi"

    def __init__(self, slaves, links):
        self.order = list(range(len(slaves)))

    def step(self, x, t: float, t1: float, h: float) -> None:
        for i in self.order:                # every feed from the values at t_k
            x.feed(i, t)
        for i in self.order:
            x.do_step(i, t, h)
        for i in self.order:
            x.read(i, t1)


ALGORITHMS = {a.name: a for a in (GaussSeidel, Jacobi)}


def gauss_seidel_order(slaves, links) -> list[int]:
    """Kahn's algorithm on the direct-feedthrough graph, the ready slave
    listed first in the SSD going first; a cycle is an algebraic loop."""
    order, rest = _topological(len(slaves), links, lambda link: link.target_name in
                               slaves[link.target].feedthrough())
    if rest:
        loop = [slaves[i].name for i in rest]
        raise MasterError("algebraic loop: " + " -> ".join(loop) + " feed each other "
                          "through outputs that depend directly on their inputs")
    return order


def start_links(slaves, links) -> list:
    """The links in the order the initial values flow: a source after
    those feeding the inputs its outputs in initialisation mode are
    computed from (its InitialUnknowns), so that one round of transfers
    carries the values and a second finds nothing changed. Such a graph
    without a cycle has one fixed point, whatever the order; where the
    start values wait for each other in a cycle, which may have several,
    the links keep the SSD's order, so the rounds settle where they
    always did."""
    order, rest = _topological(len(slaves), links, lambda link: link.target_name in
                               slaves[link.target].start_inputs())
    if rest:
        return list(links)
    rank = {i: r for r, i in enumerate(order)}
    return sorted(links, key=lambda link: rank[link.source])


def _topological(n: int, links, waits_for) -> tuple[list[int], list[int]]:
    """Kahn's algorithm on the graph of the ``links`` a target ``waits_for``
    (the ready slave with the lowest index first): the order, and the
    slaves left on cycles."""
    import heapq
    waits = [set() for _ in range(n)]                 # i comes after these
    for link in links:
        if link.source != link.target and waits_for(link):
            waits[link.target].add(link.source)
    feeds = [[] for _ in range(n)]
    for i, sources in enumerate(waits):
        for source in sources:
            feeds[source].append(i)
    count = [len(w) for w in waits]
    ready = [i for i in range(n) if not count[i]]
    heapq.heapify(ready)
    order = []
    while ready:
        i = heapq.heappop(ready)
        order.append(i)
        for j in feeds[i]:
            count[j] -= 1
            if not count[j]:
                heapq.heappush(ready, j)
    done = set(order)
    return order, [i for i in range(n) if i not in done]
