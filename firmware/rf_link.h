/* RoboFish console link: the robot's side of the radio/serial protocol to the console
 * (`robofish console`, docs/console_link.md has the frame table).
 *
 * A frame on the wire is 0x00, COBS(header, payload, CRC-32), 0x00.  The header is
 * version (1 byte, RF_LINK_VERSION), type (1), sequence (2), payload length (2); the CRC
 * is zlib's CRC-32 of header and payload; every field little-endian.  The 0x00 bytes
 * delimit frames (COBS leaves none inside one), so a torn frame or line noise costs that
 * frame alone: the parser starts afresh at each 0x00.
 *
 * C99, no heap, no globals: all state is the caller's RfLink (rf_link_init once), beside
 * its RfController.  Contexts: rf_link_tick may run in the servo interrupt while
 * rf_link_receive and rf_link_decide run in the main loop (the interrupt builds its frames
 * in a buffer of its own and shares with the main loop only 32-bit words that one side
 * writes whole: ticks, swimming, telemetry_every); rf_link_receive and rf_link_decide must
 * not preempt each other (a UART interrupt puts the bytes in a ring buffer of the robot's,
 * the main loop feeds them).  Every
 * received frame gets exactly one reply frame (a STATUS, or INFO / LAYER_DATA for the
 * queries); a refused frame changes nothing in the RfController, so no joint moves for
 * it.  The joints themselves always go through rf_cpg_tick's limits: within the servo's
 * travel and speed (robofish_fw.h). */
#ifndef RF_LINK_H
#define RF_LINK_H

#include <stddef.h>
#include <stdint.h>

#include "robofish_fw.h"

#define RF_LINK_VERSION 1u
#define RF_LINK_HEADER 6u
#define RF_LINK_CRC 4u
#define RF_LINK_MAX_PAYLOAD 248u
#define RF_LINK_MAX_FRAME (RF_LINK_HEADER + RF_LINK_MAX_PAYLOAD + RF_LINK_CRC)
/* COBS adds one byte per 254 and one more; the wire adds the two delimiters */
#define RF_LINK_MAX_ENCODED (RF_LINK_MAX_FRAME + RF_LINK_MAX_FRAME / 254u + 1u)
#define RF_LINK_MAX_WIRE (RF_LINK_MAX_ENCODED + 2u)
/* floats in one LOAD_CHUNK or LAYER_DATA frame */
#define RF_LINK_MAX_VALUES 60u
#define RF_LINK_LAYER_VALUES (RF_OUTPUT_WEIGHTS + RF_N_ACTIONS)
#define RF_LINK_MAX_TELEMETRY_EVERY 60000u
#define RF_LINK_JOINTS_PAYLOAD 38u
#define RF_LINK_DECISION_PAYLOAD (58u + 4u * RF_N_ACTIONS)
#define RF_LINK_INFO_PAYLOAD 64u
#define RF_LINK_SIM_RESET_PAYLOAD (4u * RF_PARAMS)
#define RF_LINK_SIM_STEP_PAYLOAD 18u
#define RF_LINK_SIM_JOINTS_PAYLOAD 60u
#define RF_LINK_SIM_MAX_TICKS 1000u

/* Simulation mode (processor in the loop, docs/console_link.md): compiled in only with
 * -DRF_LINK_SIMULATION=1.  Without it SIM_RESET and SIM_STEP are unknown commands, so a
 * robot's flight build never takes its sensor values or its clock from the link. */
#ifndef RF_LINK_SIMULATION
#define RF_LINK_SIMULATION 0
#endif

#if RF_LINK_SIMULATION
/* The measurement of Controller.fmu (firmware/fmu/rf_fmu.c, input_timing 0), step by step:
 * one u, v sample per step (the plant's at the step's start), averaged over each swimming
 * period of round(1 / (f h)) steps in double, the decision at the start of the step after
 * the period ends, in the rhythm of `robofish adapt`. */
typedef struct {
    double sum_u, v_min, v_max;   /* the period being measured */
    int32_t ready;                /* a SIM_RESET was accepted */
    int32_t samples, period_steps, steps, periods, ticks_per_step;
} RfSim;
#endif

/* Frame types: commands (console -> robot) below 0x80, replies and telemetry from 0x80. */
typedef enum {
    RF_CMD_PING = 0x01,          /* -> INFO */
    RF_CMD_START = 0x02,         /* swim: the N-CPG on the agent's parameters, decisions on */
    RF_CMD_STOP = 0x03,          /* rest: amplitudes to 0 (ramped, servo-limited), decisions off */
    RF_CMD_SET_CPG = 0x04,       /* the agent's 4 amplitudes and 3 lags, deg */
    RF_CMD_LOAD_BEGIN = 0x05,    /* an output-layer upload of n_w weights and n_b biases */
    RF_CMD_LOAD_CHUNK = 0x06,    /* its values from an offset */
    RF_CMD_LOAD_COMMIT = 0x07,   /* its check value: the layer replaces the learned one */
    RF_CMD_READ_LAYER = 0x08,    /* -> LAYER_DATA: values of the learned layer */
    RF_CMD_SET_TELEMETRY = 0x09, /* a JOINTS frame every n ticks (0: none) */
    RF_CMD_SIM_RESET = 0x0A,     /* simulation builds only: a fresh controller, swimming -> SIM_JOINTS at tick 0 */
    RF_CMD_SIM_STEP = 0x0B,      /* simulation builds only: one step's u, v, its ticks -> SIM_JOINTS */
    RF_TLM_STATUS = 0x80,
    RF_TLM_INFO = 0x81,
    RF_TLM_LAYER_DATA = 0x82,
    RF_TLM_JOINTS = 0x83,
    RF_TLM_DECISION = 0x84,
    RF_TLM_SIM_JOINTS = 0x85,    /* the reply to SIM_STEP (the joint commands at the step's end) and SIM_RESET */
} RfLinkType;

/* The code of a STATUS frame: what became of a received frame. */
typedef enum {
    RF_LINK_OK = 0,
    RF_LINK_BAD_CRC = 1,         /* CRC mismatch or broken COBS: header not trusted */
    RF_LINK_UNKNOWN_COMMAND = 2,
    RF_LINK_BAD_LENGTH = 3,      /* frame too short or too long, or a payload length not the command's */
    RF_LINK_OUT_OF_RANGE = 4,    /* a value outside its range (detail: its index) */
    RF_LINK_BAD_SHAPE = 5,       /* an upload of another shape than the network's, or past its end */
    RF_LINK_WRONG_VERSION = 6,
    RF_LINK_BAD_CHECK_VALUE = 7, /* an uploaded layer whose check value is not its own on this network */
    RF_LINK_NOT_READY = 8,       /* a chunk or commit without its begin, a chunk out of order */
} RfLinkCode;

/* Flags of a DECISION frame. */
#define RF_DECISION_REVERTED 0x01u
#define RF_DECISION_CONSTRAINT 0x02u
#define RF_DECISION_TERMINATED 0x04u
#define RF_DECISION_LEARNED 0x08u
#define RF_DECISION_NOT_FINITE 0x10u

typedef struct {
    uint8_t rx[RF_LINK_MAX_ENCODED];   /* COBS bytes since the last 0x00 */
    uint8_t frame[RF_LINK_MAX_FRAME];  /* the frame decoded from them */
    uint8_t payload[RF_LINK_MAX_PAYLOAD];   /* a reply or a DECISION being built (main loop) */
    uint8_t joints_payload[RF_LINK_JOINTS_PAYLOAD];   /* a JOINTS frame being built (servo interrupt) */
    uint32_t rx_len;
    int32_t rx_overflow;               /* more than RF_LINK_MAX_ENCODED bytes before a 0x00 */
    int32_t swimming;                  /* START ... STOP */
    uint32_t telemetry_every;          /* ticks between JOINTS frames, 0: none */
    uint32_t ticks, decisions;         /* since rf_link_init */
    uint16_t joints_seq, decision_seq; /* sequence numbers of the robot's own frames, one counter per context */
    int32_t loading;                   /* a LOAD_BEGIN was accepted */
    uint32_t staged_count;             /* values received so far */
    float staged[RF_LINK_LAYER_VALUES];   /* the upload: weights row-major, then biases */
    uint32_t frames_ok, frames_refused;
#if RF_LINK_SIMULATION
    RfSim sim;
#endif
} RfLink;

/* sizeof(RfLink), for callers that allocate it from another language. */
size_t rf_link_size(void);

/* Resting, no upload, a JOINTS frame every 20 ticks (50 Hz at the 1 ms servo period). */
void rf_link_init(RfLink *l);

/* One received byte.  When it ends a frame (a 0x00 after at least one byte), the frame is
 * checked and dispatched onto c, and its reply written into out: returns the reply's
 * length, 0 when the byte ends no frame.  out must hold RF_LINK_MAX_WIRE bytes: with
 * less (or a NULL l, c or out) the byte is dropped and nothing changes. */
size_t rf_link_receive(RfLink *l, RfController *c, uint8_t byte, uint8_t *out, size_t cap);

/* One servo period: rf_cpg_tick(c, theta, dtheta) (its status in *status, may be NULL),
 * and every telemetry_every ticks a JOINTS frame into out: returns its length (0: none,
 * or cap < RF_LINK_MAX_WIRE). */
size_t rf_link_tick(RfLink *l, RfController *c, float theta[RF_JOINTS], float dtheta[RF_JOINTS],
                    RfStatus *status, uint8_t *out, size_t cap);

/* A decision while swimming: rf_decide(c, mean_u, v_range, d) (its status in *status, may
 * be NULL; d may be NULL) and its DECISION frame into out: returns its length.  While
 * resting nothing is decided (the joints stay at rest): 0, *status RF_OK, d untouched. */
size_t rf_link_decide(RfLink *l, RfController *c, float mean_u, float v_range, RfDecision *d,
                      RfStatus *status, uint8_t *out, size_t cap);

/* A frame of `type` with `seq` and payload[0..n-1] onto the wire into out (delimiters
 * included): its length, 0 when n > RF_LINK_MAX_PAYLOAD or it does not fit in cap. */
size_t rf_link_write_frame(uint8_t type, uint16_t seq, const uint8_t *payload, size_t n, uint8_t *out, size_t cap);

#endif
