"""The compiled kernel\x27s C source and its build script (see ``toro_balance.kernel``)."""
