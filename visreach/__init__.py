"""visreach: closed-loop failures of vision-based controllers, found with Hamilton-Jacobi reachability."""

__version__ = "0.1.0"
