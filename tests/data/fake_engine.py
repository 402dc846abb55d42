"""A stand-in engine for error-handling unit tests only: crash, hang, NaN, progress records,
or a checkpoint saved before a crash."""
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
if mode == "progress":
    for layer in (1, 2):
        print('RFCA_PROGRESS {"layer": %d, ' % layer, end="", flush=True)   # a line written in two parts
        time.sleep(0.2)
        print('"layers": 2}', flush=True)
    sys.exit(0)
if mode == "incomplete":
    sys.exit(0)
if mode == "checkpoint":   # saves a layer checkpoint, then crashes
    with open("checkpoint.yade.gz", "w") as out:
        out.write("layer 1 of the new attempt")
    sys.exit(1)
