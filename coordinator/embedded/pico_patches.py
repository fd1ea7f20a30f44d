"""The patches cornet applies to the zenoh-pico 1.9.0 source before building it
(coordinator/embedded/c_build.py; docs/embedded.md, "Known limits" and "Topology: why a
router"): (file, text, replacement, why). Each text must occur exactly once in its file, so
another zenoh-pico version is refused, not mis-patched; the build cache's key hashes this
table, so a changed patch rebuilds zenoh-pico and every C agent.
"""

# Patches applied to the zenoh-pico source before it is built: (file, text, replacement, why).
# 1.9.0 treats an UndeclareToken of a liveliness token it never saw as a fatal processing error:
# the read task closes the session ("Connection compromised due to message processing error"),
# and freeing the transport while the main thread publishes crashes the program (SIGSEGV in
# _z_wbuf_put, seen on a restarted C agent at a graph switch, when edge tokens go). Such an
# undeclare is harmless (there is nothing to remove): it is logged and ignored.
ZENOH_PICO_PATCHES = (
    ("src/session/liveliness.c",
     "    } else {\n        _Z_ERROR_LOG(_Z_ERR_ENTITY_UNKNOWN);\n        ret = _Z_ERR_ENTITY_UNKNOWN;\n    }\n"
     "    _z_session_mutex_unlock(zn);\n\n    if (_z_keyexpr_check(&key)) {",
     "    } else {\n        _Z_INFO(\"cornet patch: undeclare of an unknown liveliness token %u ignored\", (unsigned)id);\n"
     "    }\n    _z_session_mutex_unlock(zn);\n\n    if (_z_keyexpr_check(&key)) {",
     "an undeclare of an unknown liveliness token is not fatal"),
    # The race behind that crash, still in upstream's main (0ffe44a0, Jul 2026; open upstream: issues
    # #1033 and #1293, PR #1205 unmerged): when the read or lease task finds the link broken it
    # tears the transport down (_zp_unicast_failed_result: _z_transport_clear frees the TX
    # buffer and destroys the TX mutex) holding only the session's transport mutex, while an
    # application thread's put (_z_send_n_msg) writes into that buffer under the TX mutex alone.
    # A client's send now takes the transport mutex (recursive; the teardown and the reconnect
    # hold it) and finds the transport gone instead of freed memory: the put fails, the
    # session reconnects. Peer mode is left as it is (its peers are dropped under the peer
    # mutex its sends hold; taking the transport mutex there would invert that lock order).
    ("src/transport/common/tx.c", '#include "zenoh-pico/transport/common/tx.h"\n',
     '#include "zenoh-pico/transport/common/tx.h"\n#include "zenoh-pico/session/utils.h"\n',
     "the transport mutex in tx.c"),
    ("src/transport/common/tx.c",
     "            if (zn->_mode == Z_WHATAMI_CLIENT) {\n"
     "                ret = _z_transport_tx_send_n_msg(ztc, z_msg, reliability, cong_ctrl, NULL);\n"
     "            } else if",
     "            if (zn->_mode == Z_WHATAMI_CLIENT) {\n"
     "                _z_session_transport_mutex_lock(zn);   /* cornet patch: not under a teardown */\n"
     "                ret = zn->_tp._type == _Z_TRANSPORT_UNICAST_TYPE\n"
     "                          ? _z_transport_tx_send_n_msg(ztc, z_msg, reliability, cong_ctrl, NULL)\n"
     "                          : _Z_ERR_TRANSPORT_NOT_AVAILABLE;\n"
     "                _z_session_transport_mutex_unlock(zn);\n"
     "            } else if",
     "a client's send excluded from the transport's teardown"),
    # What tore the transport down in the fuzzed mixed-fleet test (diagnosed from zenoh-pico's
    # debug log, CORNET_ZENOH_PICO_LOG=debug: "Handling _Z_N_PUSH" then "Connection compromised
    # due to message processing error: -109", 2 runs of 4): at a graph switch the C agent
    # unsubscribes from a neighbour, which undeclares the subscriber's local key expression id;
    # samples the router had already sent on that id arrive after it and cannot be resolved
    # (_Z_ERR_KEYEXPR_UNKNOWN), which 1.9.0 (and upstream main) treats as fatal for the whole
    # session. A sample or declaration on a key expression id no longer known is dropped and
    # counted instead (_z_cornet_unknown_keyexpr_drops; the C agent reports it at exit).
    ("src/session/rx.c", '#include "zenoh-pico/utils/logging.h"\n',
     '#include "zenoh-pico/utils/logging.h"\n\nsize_t _z_cornet_unknown_keyexpr_drops = 0;   /* cornet patch */\n',
     "the unknown key expression counter"),
    ("src/session/rx.c",
     "            ret = _z_trigger_push(zn, &msg->_body._push, msg->_reliability, peer);\n            break;\n",
     "            ret = _z_trigger_push(zn, &msg->_body._push, msg->_reliability, peer);\n"
     "            if (ret == _Z_ERR_KEYEXPR_UNKNOWN) {   /* cornet patch: undeclared while in flight */\n"
     "                _z_cornet_unknown_keyexpr_drops++;\n"
     "                _Z_INFO(\"cornet patch: a sample on an unknown key expression id dropped\");\n"
     "                ret = _Z_RES_OK;\n"
     "            }\n            break;\n",
     "a sample on an unknown key expression id is dropped"),
    ("src/session/rx.c",
     "            ret = _z_handle_declare(zn, &msg->_body._declare, peer);\n            break;\n",
     "            ret = _z_handle_declare(zn, &msg->_body._declare, peer);\n"
     "            if (ret == _Z_ERR_KEYEXPR_UNKNOWN) {   /* cornet patch */\n"
     "                _z_cornet_unknown_keyexpr_drops++;\n"
     "                _Z_INFO(\"cornet patch: a declaration on an unknown key expression id dropped\");\n"
     "                ret = _Z_RES_OK;\n"
     "            }\n            break;\n",
     "a declaration on an unknown key expression id is dropped"),
    # QoS on the unicast link (docs/embedded.md, "Topology: why a router"). zenoh-pico 1.9.0 asks
    # for no QoS in its InitSyn, so a router's link to it has one TX queue for all priorities, and
    # there the router's pipeline (zenoh io/zenoh-transport/src/common/pipeline.rs) sets the
    # congested bit of Priority::DEFAULT (Data) when a congestion-DROP sample finds no batch in
    # time (TransmissionPipelineProducer::push_network_message) but its refill clears the bit of
    # the queue's index (TransmissionPipelineConsumer::refill: stage 0, Priority::Control): after
    # one congestion every later DROP sample to the client is dropped for good (the 1 kHz fleet's
    # stall, bench/zenoh_pico_router_rate.py --burst). With QoS the queue index is the priority
    # and the bit is cleared. So the InitSyn carries the QoS extension (0x01, unit), and the RX
    # side does what QoS asks of a receiver: a frame or fragment may carry the QoS extension
    # (0x31: id 1, z64, mandatory; its low 3 bits the priority, Data when absent), and each
    # priority has its own sequence numbers (all starting at the peer's initial SN). zenoh-pico's
    # own frames carry no extension: the router takes them as Data, one SN space, as before. A
    # fragment chain interrupted by a fragment of another priority is dropped (not mixed).
    ("include/zenoh-pico/protocol/definitions/transport.h",
     "    _z_zbuf_t *_payload;\n    _z_zint_t _sn;\n} _z_t_msg_frame_t;",
     "    _z_zbuf_t *_payload;\n    _z_zint_t _sn;\n    uint8_t _cornet_prio;   /* cornet patch: QoS priority */\n"
     "} _z_t_msg_frame_t;",
     "QoS: a frame's priority"),
    ("include/zenoh-pico/protocol/definitions/transport.h",
     "    bool first;\n    bool drop;\n} _z_t_msg_fragment_t;",
     "    bool first;\n    bool drop;\n    uint8_t _cornet_prio;   /* cornet patch: QoS priority */\n} _z_t_msg_fragment_t;",
     "QoS: a fragment's priority"),
    ("include/zenoh-pico/transport/transport.h",
     "    // SN numbers\n    _z_zint_t _sn_rx_reliable;\n    _z_zint_t _sn_rx_best_effort;\n    bool _pending;",
     "    // SN numbers (cornet patch: one per QoS priority)\n    _z_zint_t _sn_rx_reliable[Z_PRIORITIES_NUM];\n"
     "    _z_zint_t _sn_rx_best_effort[Z_PRIORITIES_NUM];\n"
     "    uint8_t _cornet_dbuf_prio_reliable;   /* the priority of the fragment chain being reassembled */\n"
     "    uint8_t _cornet_dbuf_prio_best_effort;\n    bool _pending;",
     "QoS: sequence numbers per priority"),
    ("src/transport/peer.c",
     "    dst->_sn_rx_reliable = src->_sn_rx_reliable;\n    dst->_sn_rx_best_effort = src->_sn_rx_best_effort;\n",
     "    for (int p = 0; p < Z_PRIORITIES_NUM; p++) {   /* cornet patch: per priority */\n"
     "        dst->_sn_rx_reliable[p] = src->_sn_rx_reliable[p];\n"
     "        dst->_sn_rx_best_effort[p] = src->_sn_rx_best_effort[p];\n    }\n"
     "    dst->_cornet_dbuf_prio_reliable = src->_cornet_dbuf_prio_reliable;\n"
     "    dst->_cornet_dbuf_prio_best_effort = src->_cornet_dbuf_prio_best_effort;\n",
     "QoS: the per-priority SNs copied"),
    ("src/transport/peer.c",
     "    peer->_sn_rx_reliable = initial_sn_rx;\n    peer->_sn_rx_best_effort = initial_sn_rx;\n",
     "    for (int p = 0; p < Z_PRIORITIES_NUM; p++) {   /* cornet patch: every priority starts there */\n"
     "        peer->_sn_rx_reliable[p] = initial_sn_rx;\n        peer->_sn_rx_best_effort[p] = initial_sn_rx;\n    }\n"
     "    peer->_cornet_dbuf_prio_reliable = Z_PRIORITY_DATA;\n    peer->_cornet_dbuf_prio_best_effort = Z_PRIORITY_DATA;\n",
     "QoS: the per-priority SNs initialised"),
    ("src/protocol/codec/transport.c",
     "    if (msg->_patch != _Z_NO_PATCH) {\n        if (_Z_HAS_FLAG(header, _Z_FLAG_T_Z)) {\n",
     "    if (msg->_patch != _Z_NO_PATCH) {\n        if (_Z_HAS_FLAG(header, _Z_FLAG_T_Z)) {\n"
     "            if (!_Z_HAS_FLAG(header, _Z_FLAG_T_INIT_A)) {   /* cornet patch: QoS asked for in InitSyn */\n"
     "                _Z_RETURN_IF_ERR(_z_uint8_encode(wbf, 0x01 | _Z_MSG_EXT_ENC_UNIT | _Z_MSG_EXT_FLAG_Z));\n"
     "            }\n",
     "QoS: the InitSyn's QoS extension"),
    ("src/protocol/codec/transport.c",
     "z_result_t _z_frame_decode(_z_t_msg_frame_t *msg, _z_zbuf_t *zbf, uint8_t header) {\n",
     "#define _Z_CORNET_EXT_QOS (0x01 | _Z_MSG_EXT_ENC_ZINT | _Z_MSG_EXT_FLAG_M)   /* cornet patch */\n"
     "static z_result_t _z_cornet_frame_decode_ext(_z_msg_ext_t *extension, void *ctx) {\n"
     "    if (_Z_EXT_FULL_ID(extension->_header) == _Z_CORNET_EXT_QOS) {\n"
     "        *(uint8_t *)ctx = (uint8_t)(extension->_body._zint._val & 0x07);\n"
     "    } else if (_Z_MSG_EXT_IS_MANDATORY(extension->_header)) {\n"
     "        _Z_ERROR_LOG(_Z_ERR_MESSAGE_EXTENSION_MANDATORY_AND_UNKNOWN);\n"
     "        return _Z_ERR_MESSAGE_EXTENSION_MANDATORY_AND_UNKNOWN;\n    }\n    return _Z_RES_OK;\n}\n\n"
     "z_result_t _z_frame_decode(_z_t_msg_frame_t *msg, _z_zbuf_t *zbf, uint8_t header) {\n",
     "QoS: a frame's extension decoded"),
    ("src/protocol/codec/transport.c",
     "    if (_Z_HAS_FLAG(header, _Z_FLAG_T_Z)) {\n        _Z_RETURN_IF_ERR(_z_msg_ext_skip_non_mandatories(zbf, 0x04));\n    }\n",
     "    msg->_cornet_prio = Z_PRIORITY_DATA;   /* cornet patch: Data without the QoS extension */\n"
     "    if (_Z_HAS_FLAG(header, _Z_FLAG_T_Z)) {\n"
     "        _Z_RETURN_IF_ERR(_z_msg_ext_decode_iter(zbf, _z_cornet_frame_decode_ext, &msg->_cornet_prio));\n    }\n",
     "QoS: a frame's priority read"),
    ("src/protocol/codec/transport.c",
     "    } else if (_Z_EXT_FULL_ID(extension->_header) == _Z_MSG_EXT_ID_FRAGMENT_DROP) {\n        msg->drop = true;\n",
     "    } else if (_Z_EXT_FULL_ID(extension->_header) == _Z_MSG_EXT_ID_FRAGMENT_DROP) {\n        msg->drop = true;\n"
     "    } else if (_Z_EXT_FULL_ID(extension->_header) == _Z_CORNET_EXT_QOS) {   /* cornet patch */\n"
     "        msg->_cornet_prio = (uint8_t)(extension->_body._zint._val & 0x07);\n",
     "QoS: a fragment's priority read"),
    ("src/protocol/codec/transport.c",
     "    msg->first = false;\n    msg->drop = false;\n",
     "    msg->first = false;\n    msg->drop = false;\n    msg->_cornet_prio = Z_PRIORITY_DATA;   /* cornet patch */\n",
     "QoS: a fragment's default priority"),
    ("src/transport/unicast/rx.c",
     "        if (_z_sn_precedes(ztu->_common._sn_res, peer->_sn_rx_reliable, msg->_sn)) {\n"
     "            peer->_sn_rx_reliable = msg->_sn;\n",
     "        if (_z_sn_precedes(ztu->_common._sn_res, peer->_sn_rx_reliable[msg->_cornet_prio], msg->_sn)) {\n"
     "            peer->_sn_rx_reliable[msg->_cornet_prio] = msg->_sn;   /* cornet patch: per priority */\n",
     "QoS: a reliable frame's SN per priority"),
    ("src/transport/unicast/rx.c",
     "        if (_z_sn_precedes(ztu->_common._sn_res, peer->_sn_rx_best_effort, msg->_sn)) {\n"
     "            peer->_sn_rx_best_effort = msg->_sn;\n",
     "        if (_z_sn_precedes(ztu->_common._sn_res, peer->_sn_rx_best_effort[msg->_cornet_prio], msg->_sn)) {\n"
     "            peer->_sn_rx_best_effort[msg->_cornet_prio] = msg->_sn;   /* cornet patch: per priority */\n",
     "QoS: a best-effort frame's SN per priority"),
    ("src/transport/unicast/rx.c",
     "        if (_z_sn_precedes(ztu->_common._sn_res, peer->_sn_rx_reliable, msg->_sn)) {\n"
     "            consecutive = _z_sn_consecutive(ztu->_common._sn_res, peer->_sn_rx_reliable, msg->_sn);\n"
     "            peer->_sn_rx_reliable = msg->_sn;\n",
     "        if (_z_sn_precedes(ztu->_common._sn_res, peer->_sn_rx_reliable[msg->_cornet_prio], msg->_sn)) {\n"
     "            consecutive = _z_sn_consecutive(ztu->_common._sn_res, peer->_sn_rx_reliable[msg->_cornet_prio], msg->_sn) &&\n"
     "                          peer->_cornet_dbuf_prio_reliable == msg->_cornet_prio;   /* cornet patch */\n"
     "            peer->_cornet_dbuf_prio_reliable = msg->_cornet_prio;\n"
     "            peer->_sn_rx_reliable[msg->_cornet_prio] = msg->_sn;\n",
     "QoS: a reliable fragment's SN per priority"),
    ("src/transport/unicast/rx.c",
     "        if (_z_sn_precedes(ztu->_common._sn_res, peer->_sn_rx_best_effort, msg->_sn)) {\n"
     "            consecutive = _z_sn_consecutive(ztu->_common._sn_res, peer->_sn_rx_best_effort, msg->_sn);\n"
     "            peer->_sn_rx_best_effort = msg->_sn;\n",
     "        if (_z_sn_precedes(ztu->_common._sn_res, peer->_sn_rx_best_effort[msg->_cornet_prio], msg->_sn)) {\n"
     "            consecutive = _z_sn_consecutive(ztu->_common._sn_res, peer->_sn_rx_best_effort[msg->_cornet_prio], msg->_sn) &&\n"
     "                          peer->_cornet_dbuf_prio_best_effort == msg->_cornet_prio;   /* cornet patch */\n"
     "            peer->_cornet_dbuf_prio_best_effort = msg->_cornet_prio;\n"
     "            peer->_sn_rx_best_effort[msg->_cornet_prio] = msg->_sn;\n",
     "QoS: a best-effort fragment's SN per priority"),
    ("src/protocol/definitions/transport.c",
     "void _z_t_msg_copy_frame(_z_t_msg_frame_t *clone, _z_t_msg_frame_t *msg) {\n    clone->_sn = msg->_sn;\n",
     "void _z_t_msg_copy_frame(_z_t_msg_frame_t *clone, _z_t_msg_frame_t *msg) {\n    clone->_sn = msg->_sn;\n"
     "    clone->_cornet_prio = msg->_cornet_prio;   /* cornet patch */\n",
     "QoS: a copied frame keeps its priority"),
    ("src/protocol/definitions/transport.c",
     "    clone->first = msg->first;\n    clone->drop = msg->drop;\n",
     "    clone->first = msg->first;\n    clone->drop = msg->drop;\n    clone->_cornet_prio = msg->_cornet_prio;   /* cornet patch */\n",
     "QoS: a copied fragment keeps its priority"),
    # -Os instead of its -O3 for Release on Unix: 179 kB of program text instead of 357 kB
    ("CMakeLists.txt", "  if(UNIX)\n    add_compile_options(-pipe -O3)", "  if(UNIX)\n    add_compile_options(-pipe -Os)",
     "zenoh-pico built for size"),
)
