"""The papers' control laws, each a `cosim.controller.Controller`.

See docs/controllers.md for every controller's ports and parameters.
"""
