import os
import sys

# tests/fe_reference.py (the independent finite-element model) is imported as a module
sys.path.insert(0, os.path.dirname(__file__))
