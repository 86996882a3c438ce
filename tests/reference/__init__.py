"""Plain numpy references of the compiled library code; the tests compare against them."""
