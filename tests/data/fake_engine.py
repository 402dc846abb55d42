"""A stand-in engine for error-handling unit tests only: it crashes, hangs or reports NaN."""
import sys
import time

mode = sys.argv[1]
print("fake engine starting", mode, flush=True)
if mode == "crash":
    print("Traceback: something broke in the deck", flush=True)
    sys.exit(1)
if mode == "hang":
    time.sleep(600)
if mode == "nan":
    print("RFCA_NAN at iteration 12", flush=True)
    sys.exit(3)
if mode == "incomplete":
    sys.exit(0)
