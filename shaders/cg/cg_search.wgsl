// Kernel (implicit integrator), one thread per node, first in each iteration k: the
// iteration's search direction P_k = Z + beta P_(k-1) (P_0 = Z), formed at this node and
// at every neighbour it reads (search_at) and stored at this node in the section of k's
// parity, its product AP = A P_k and the workgroup's partial P_k . AP over the free nodes
// (system_product). One pass where a direction kernel and a product would take two.
// Mirrors cg_search in src/cpu/kernels/cg.rs.

fn cg_search_kernel(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) {
    if (cg_finished(lid)) {
        return;
    }
    let k = u32(cg_scal[1].z);
    search_last = select(sec_search(k + 1u), NONE, k == 0u);
    search_beta = cg_scal[0].z;
    system_product(wid, nwg, lid, SEARCH);
}
