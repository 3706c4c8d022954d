"""The table of domains. A new domain is one module plus one entry here."""

from __future__ import annotations

from safecli.domains.base import DomainSpec
from safecli.domains.continuum import ContinuumSim

DOMAINS: dict[str, DomainSpec] = {
    "continuum": DomainSpec(
        name="continuum",
        title="Continuum World",
        gym_id="safecli/ContinuumWorld-v0",
        sim_cls=ContinuumSim,
        gamma=0.95,
        train_max_steps=100,
        eval_max_steps=100,
        has_model=True,
        description="2-D point robot, four terminal discs, Gaussian motion noise",
    ),
}


class UnknownDomainError(KeyError):
    pass


def get_domain(name: str) -> DomainSpec:
    try:
        return DOMAINS[name]
    except KeyError:
        known = ", ".join(sorted(DOMAINS))
        raise UnknownDomainError(f"unknown domain {name!r} (known: {known})") from None
