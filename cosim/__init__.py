"""cosim: co-simulation of robot force control and teleoperation.

Plants are FMUs, controllers are Python objects with the `Controller` interface,
an orchestrator steps both and routes every signal through links that model the
network. Every run leaves an MCAP trace. See docs/architecture.md.
"""

__version__ = "0.1.0"
