/* sizeof the kernel's and the codec's state, read from the object by coordinator/c_build.py
 * `footprint` (the RAM a board gives the agent besides the objects' own data and bss). */
#include "cornet_kernel.h"
#include "cornet_wire.h"
const uint32_t cornet_sizes[3] = {sizeof(cornet_step_t), sizeof(cornet_plant_t), sizeof(cw_doc)};
