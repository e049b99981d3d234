"""Emission: lower a kernel's graph nodes to statements (CSE per stage), print them with a
backend's printer, and render the backend's templates."""
