"""The table of domains. A new domain is one module plus one entry here."""

from __future__ import annotations

from safecli.domains.base import DomainSpec

DOMAINS: dict[str, DomainSpec] = {
    spec.name: spec
    for spec in [
        DomainSpec(
            name="subhunt",
            title="Sub Hunt",
            gym_id="safecli/SubHunt-v0",
            sim_path="safecli.domains.subhunt:SubHuntSim",
            gamma=0.95,
            train_max_steps=None,  # every episode ends within 19 steps
            eval_max_steps=None,
            has_model=True,
            description="20x20 grid, hunt an enemy submarine before it reaches its edge",
            figures=("fig2", "fig3"),
        ),
        DomainSpec(
            name="continuum",
            title="Continuum World",
            gym_id="safecli/ContinuumWorld-v0",
            sim_path="safecli.domains.continuum:ContinuumSim",
            gamma=0.95,
            train_max_steps=100,
            eval_max_steps=100,
            has_model=True,
            description="2-D point robot, four terminal discs, Gaussian motion noise",
            figures=("fig2", "fig4"),
        ),
        DomainSpec(
            name="navigation",
            title="Navigation",
            gym_id="safecli/Navigation-v0",
            sim_path="safecli.domains.navigation:NavigationSim",
            gamma=0.95,
            train_max_steps=100,
            eval_max_steps=100,
            has_model=False,
            description="car laps a walled ring clockwise to a finish line without a crash",
            figures=("fig2", "fig4"),
        ),
        DomainSpec(
            name="urban",
            title="Urban Driving",
            gym_id="safecli/UrbanDriving-v0",
            sim_path="safecli.domains.urban:UrbanSim",
            gamma=0.95,
            train_max_steps=100,
            eval_max_steps=400,
            has_model=True,
            description="T-intersection left turn past one car and one pedestrian",
            figures=("fig2", "fig4"),
        ),
        DomainSpec(
            name="highway",
            title="Intersection (highway-env)",
            gym_id="safecli/HighwayIntersection-v0",
            sim_path="safecli.domains.highway:HighwaySim",
            gamma=0.95,
            train_max_steps=None,  # highway-env's own time limit ends episodes
            eval_max_steps=None,
            has_model=False,
            description="highway-env's intersection-v0 (third-party, optional, slow)",
        ),
    ]
}


class UnknownDomainError(KeyError):
    pass


def get_domain(name: str) -> DomainSpec:
    try:
        return DOMAINS[name]
    except KeyError:
        known = ", ".join(sorted(DOMAINS))
        raise UnknownDomainError(f"unknown domain {name!r} (known: {known})") from None


def domain_names() -> list[str]:
    """Every registered domain, in the table's order (Table 1's rows, every list)."""
    return list(DOMAINS)


def domain_key(name: str) -> tuple[int, int]:
    """Sort key by the table's order; a domain it does not know (stored runs of a removed
    one) sorts after the others instead of vanishing."""
    names = list(DOMAINS)
    return (0, names.index(name)) if name in DOMAINS else (1, 0)


def domains_in_figure(figure: str) -> list[str]:
    """The domains whose row names paper figure ``figure`` ("fig2", "fig3", "fig4")."""
    return [name for name, spec in DOMAINS.items() if figure in spec.figures]


def available_domains() -> list[str]:
    """Domains whose module exists in this install (``all`` on the CLI means these)."""
    import importlib.util

    out = []
    for name, spec in DOMAINS.items():
        module = spec.sim_path.partition(":")[0]
        if importlib.util.find_spec(module) is not None:
            out.append(name)
    return out
