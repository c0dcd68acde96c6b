"""Progress of g3ar's long stages in Python: tqdm bars in notebooks and terminals.

    import g3ar, g3ar.progress
    with g3ar.progress.bars():
        g3ar.Pipeline("ws", "data/tiny", options).run()

The C++ reporters (features, graph verification, infer, merge, render) draw their own bar only
on a terminal; under Jupyter or with a callback of your own (`set_callback`) they report here.
"""
import contextlib
import threading
from typing import Callable, Dict, Optional

from . import _core

ProgressCallback = Callable[[str, int, int, float, bool], None]


def set_callback(callback: Optional[ProgressCallback]) -> None:
    """Calls callback(label, done, total, seconds, finished) for every progress update of the
    library (throttled to one per 0.1 s per stage, the first and last always); None removes it.
    Called from the library's worker threads, one update at a time per stage."""
    if callback is None:
        _core.set_progress_sink(None)
        return
    _core.set_progress_sink(lambda _reporter, label, done, total, seconds, finished:
                            callback(label, done, total, seconds, finished))


@contextlib.contextmanager
def bars(**tqdm_options):
    """Draws a tqdm bar (tqdm.auto: a widget in Jupyter) per stage while the block runs."""
    try:
        from tqdm.auto import tqdm
    except ImportError as error:
        raise ImportError("g3ar.progress.bars needs tqdm (pip install tqdm, or g3ar[report])") from error
    lock = threading.Lock()
    open_bars: Dict[int, "tqdm"] = {}

    def update(reporter, label, done, total, seconds, finished):
        with lock:
            bar = open_bars.get(reporter)
            if bar is None:
                if finished and done == 0 and total == 0:
                    return
                bar = open_bars[reporter] = tqdm(total=total, desc=label, **tqdm_options)
            bar.update(done - bar.n)
            if finished:
                bar.close()
                del open_bars[reporter]

    _core.set_progress_sink(update)
    try:
        yield
    finally:
        _core.set_progress_sink(None)
        with lock:
            for bar in open_bars.values():
                bar.close()
            open_bars.clear()
