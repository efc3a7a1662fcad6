from swarm.arrays import FloatArray, IntArray

def gain_sums(
    padded: FloatArray,
    centres: IntArray,
    run_start: IntArray,
    run_lane: IntArray,
    run_length: IntArray,
    pfa: FloatArray,
    slope: FloatArray,
    h_slope: FloatArray,
    out: FloatArray,
) -> None: ...
def logistic(logodds: FloatArray, out: FloatArray) -> None: ...
def entropy_bits(logodds: FloatArray, p: FloatArray, out: FloatArray) -> None: ...
