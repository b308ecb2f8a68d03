"""The control law, observer, model and allocation: pure maths, no I/O."""
