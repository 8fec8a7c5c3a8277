"""Test and benchmark harnesses (not part of the library): RTA QP instances with a quadprog
reference, and the closed-loop Exp-2 standoff on the CW plant."""
