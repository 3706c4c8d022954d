"""Figure 2: the four domains, each drawn by its own environment (no database needed).

Each panel is ``gymnasium.make("safecli/…", render_mode="rgb_array")`` reset with a fixed
seed and stepped a few times with seeded random actions, then ``env.render()`` — the
picture is whatever the domain's own ``render_frame`` draws, so it shows the real
geometry. A domain whose module is missing or fails to build gets a "domain not
available" panel instead, and the figure is still written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safecli.report.plotting import ENV_TITLE, FigureResult, new_figure, no_data, save

STEPS = 6
SEED = 3

CAPTION = (
    "The domains used for the experiments, each rendered by its environment after a few "
    "random steps from a fixed seed: (a) Sub Hunt (20 × 20 grid), (b) Continuum World, "
    "(c) Navigation, (d) Urban Driving."
)


def domain_frame(env_name: str, steps: int = STEPS, seed: int = SEED) -> np.ndarray:
    """RGB frame of domain ``env_name`` after up to ``steps`` seeded random steps."""
    import gymnasium as gym

    import safecli.domains  # noqa: F401  (registers the safecli/… ids)
    from safecli.domains.registry import get_domain

    env = gym.make(get_domain(env_name).gym_id, render_mode="rgb_array")
    try:
        env.reset(seed=seed)
        env.action_space.seed(seed)
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                break
        return np.asarray(env.render())
    finally:
        env.close()


def figure2(out: Path) -> FigureResult:
    """Draw Figure 2 (1 × 4 panel of domain renderings) and write fig2.png/.pdf."""
    from safecli.domains.registry import available_domains, domains_in_figure

    available = set(available_domains())
    DOMAINS = domains_in_figure("fig2")  # noqa: N806  (the rows that name this figure)
    # Square frames in a row 10 in wide; constrained layout keeps the titles on the canvas.
    n = len(DOMAINS)
    fig, axes = new_figure(1, n, 10.0, 10.0 / n + 0.5, layout="constrained")
    notes = []
    for i, env in enumerate(DOMAINS):
        ax = axes[0, i]
        label = f"({chr(ord('a') + i)}) {ENV_TITLE[env]}"
        ax.set_title(label)
        if env not in available:
            no_data(ax, f"{ENV_TITLE[env]}:\ndomain not available")
            notes.append(f"{ENV_TITLE[env]}: domain not available in this install")
            continue
        try:
            frame = domain_frame(env)
        except Exception as e:  # a domain under construction must not sink the figure
            no_data(ax, f"{ENV_TITLE[env]}:\ndomain not available\n({type(e).__name__})")
            notes.append(f"{ENV_TITLE[env]}: rendering failed: {type(e).__name__}: {e}")
            continue
        ax.imshow(frame)
        ax.set_axis_off()
    return FigureResult("fig2", save(fig, out, "fig2"), CAPTION, notes=notes)
