"""Configs of the helm-order layout (before course orders became the default)."""


def helm_orders_config(**overrides: dict):
    """The project's config with Sailing's heading choice a helm order, not a course
    (``course_orders = false``): for tests of observation blocks that sit before the course
    column, and of weights trained before it."""
    from ilfas_cosim.config import load_config

    sim = {"course_orders": False, **overrides.pop("simulation", {})}
    return load_config(overrides={"simulation": sim, **overrides})
