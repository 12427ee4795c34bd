"""jaxcl: coordination-complexity metric and complexity-ordered MARL curricula in JAX."""

__version__ = "0.1.0"
