"""A process that ignores the signals named in argv[1] (e.g. INT,TERM) and never exits."""

import signal
import sys
import time

for name in filter(None, (sys.argv[1] if len(sys.argv) > 1 else '').split(',')):
    signal.signal(getattr(signal, f'SIG{name}'), signal.SIG_IGN)
print('ready', flush=True)
while True:
    time.sleep(1.0)
