/*
 * The terrain perception pipeline's shared-memory messages, for C and C++ clients.
 *
 * Contract version 1 (docs/interface.md). Each struct is the payload of an iceoryx2
 * publish-subscribe service; iceoryx2 compares the payload's type name (TERRAIN_TYPE_NAME_*),
 * size and alignment when a port connects, so a client must declare exactly these.
 * Every field is little-endian as the machine stores it (the processes share one machine);
 * there is no implicit padding: the reserved fields are explicit and always 0.
 * Timestamps are nanoseconds of CLOCK_MONOTONIC, which every process of the machine shares.
 *
 * The test common/tests/c_header.rs compiles this header with the system C compiler and
 * compares every size and offset with the Rust types.
 */
#ifndef TERRAIN_H
#define TERRAIN_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define TERRAIN_CONTRACT_KEY "terrain.contract"
#define TERRAIN_CONTRACT_VERSION "2"

#define TERRAIN_MAX_CHANNELS 24
#define TERRAIN_MAX_CLASSES 16
#define TERRAIN_MAX_MODALITIES 8
#define TERRAIN_MAX_STREAMS 64 /* a stream_id is below this */

/* GroundTruth.contact outside stance, and GroundTruth.terrain when unknown. */
#define TERRAIN_NO_CONTACT UINT32_MAX
#define TERRAIN_NO_TERRAIN UINT16_MAX

#define TERRAIN_TYPE_NAME_SENSOR_SAMPLE "terrain::SensorSample"
#define TERRAIN_TYPE_NAME_END_OF_STREAM "terrain::EndOfStream"
#define TERRAIN_TYPE_NAME_PREDICTION "terrain::Prediction"
#define TERRAIN_TYPE_NAME_PREDICTIONS_END "terrain::PredictionsEnd"

/* Why a stream ended (terrain_end_of_stream.end_reason). */
#define TERRAIN_END_SOURCE_END 0    /* the source had no more readings */
#define TERRAIN_END_DURATION 1      /* the run's duration was reached */
#define TERRAIN_END_STOPPED 2       /* a stop request (SIGINT, SIGTERM) */
#define TERRAIN_END_CUT_SHORT 3     /* the source was cut short or damaged */
#define TERRAIN_END_SOURCE_FAILED 4 /* the source failed */

/* Event ids a writer notifies on a topic's event service. */
#define TERRAIN_EVENT_DATA 0
#define TERRAIN_EVENT_END 1
#define TERRAIN_EVENT_HELLO 2

/* Evaluation-only ground truth; the classifier never decides with it. 8 bytes, align 4. */
typedef struct terrain_ground_truth {
    uint32_t contact;   /* true contact's index in its stream, TERRAIN_NO_CONTACT in swing */
    uint16_t terrain;   /* terrain class index, TERRAIN_NO_TERRAIN when unknown */
    uint8_t in_stance;  /* 1 in stance, 0 in swing */
    uint8_t reserved;   /* 0 */
} terrain_ground_truth;

/* One reading of one stream: "terrain/samples". 144 bytes, align 8. */
typedef struct terrain_sensor_sample {
    uint64_t sequence;         /* from 0, +1 per reading of the stream; a gap is a loss */
    uint64_t sensor_time_ns;   /* when measured, on the stream's own clock */
    uint64_t publish_time_ns;  /* when sent, CLOCK_MONOTONIC */
    uint64_t publisher_run;    /* the writer's run id: CLOCK_MONOTONIC ns at its start */
    uint32_t stream_id;        /* below 64 */
    uint32_t channel_count;    /* valid leading entries of values */
    float values[TERRAIN_MAX_CHANNELS]; /* in the model's channel order and units; rest 0 */
    terrain_ground_truth evaluation_truth;
} terrain_sensor_sample;

/* Which model produced a prediction. 40 bytes, align 8. */
typedef struct terrain_model_id {
    uint64_t digest;  /* first 8 bytes of the model file's SHA-256, little-endian */
    uint8_t name[32]; /* UTF-8, zero-padded, e.g. "haptr2-light" */
} terrain_model_id;

/* The classifier's decision for one window: "terrain/predictions" and
 * "terrain/predictions/live". 240 bytes, align 8. */
typedef struct terrain_prediction {
    uint64_t window_sequence;        /* from 0 per stream and publisher run; a gap is a miss */
    uint64_t first_sample_sequence;  /* the window's first reading (the contact onset) */
    uint64_t last_sample_sequence;
    uint64_t last_sample_publish_ns; /* end-to-end latency starts here */
    uint64_t last_sample_receive_ns;
    uint64_t inference_start_ns;
    uint64_t inference_end_ns;
    uint64_t publish_time_ns;
    uint64_t publisher_run;
    uint64_t classifier_run;
    terrain_model_id model;
    uint32_t stream_id;
    uint16_t class_index;            /* the predicted class (Rust: `class`) */
    uint16_t class_count;            /* valid leading entries of probabilities */
    terrain_ground_truth evaluation_truth;
    float probabilities[TERRAIN_MAX_CLASSES];
    float modality_weights[TERRAIN_MAX_MODALITIES]; /* all 0 without a Modality Attention Layer */
    uint32_t engine;                 /* 1 native, 2 tract, 3 classical, 0 not said */
    uint32_t reserved;               /* 0 */
} terrain_prediction;

/* A stream's end, from its writer: "terrain/samples/end". 72 bytes, align 8. */
typedef struct terrain_end_of_stream {
    uint64_t samples_sent;
    uint64_t samples_unheard;    /* of samples_sent, those no reader was connected for */
    uint64_t contacts_announced; /* true contacts of the stream, by its ground truth */
    uint64_t publish_time_ns;
    uint64_t publisher_run;
    uint32_t stream_id;
    uint32_t stream_count;       /* streams of the run: a reader knows when all ended */
    uint64_t ticks_replayed;     /* ticks of the source sent */
    uint64_t source_ticks;       /* ticks the source holds, 0 when not known beforehand */
    uint32_t end_reason;         /* a TERRAIN_END_* code: why the stream ended */
    uint32_t reserved;           /* 0 */
} terrain_end_of_stream;

/* A stream's end, from the classifier: "terrain/predictions/end" and
 * "terrain/predictions/live/end". 112 bytes, align 8. */
typedef struct terrain_predictions_end {
    terrain_end_of_stream stream; /* the writer's end, as it came */
    uint64_t classifier_run;
    uint64_t samples_received;
    uint64_t samples_missing;     /* gaps between consecutive sequence numbers */
    uint64_t windows_published;   /* predictions sent for the stream */
    uint64_t windows_discarded;   /* windows with a non-finite reading, not predicted */
} terrain_predictions_end;

#ifdef __cplusplus
}
#endif

#endif /* TERRAIN_H */
