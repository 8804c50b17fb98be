"""Services: the local run loop, the run folder and its plots, the CLI, and the Zenoh
processes (router, world, agent, speculation worker) that put messaging between the
``world`` and ``org_agent`` libraries."""
