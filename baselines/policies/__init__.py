"""Every policy behind one interface (``reset(env, seed)``, ``predict(observations)``).

* :mod:`.base`: the :class:`Policy` interface;
* :mod:`.scripted`: the paper's Voronoi controller, a greedy descent, random actions;
* :mod:`.olfati_saber`: Olfati-Saber's flocking algorithm (the classical baseline);
* :mod:`.learned`: SB3 and RLlib networks as policies (their libraries imported lazily);
* :mod:`.registry`: policies by name and the ``NAME[:ARG][+filter]`` specs of the CLI.
"""

from .base import Policy
from .scripted import GreedyPolicy, RandomPolicy, VoronoiCarPolicy, VoronoiPolicy

__all__ = ["Policy", "VoronoiPolicy", "VoronoiCarPolicy", "GreedyPolicy", "RandomPolicy"]
