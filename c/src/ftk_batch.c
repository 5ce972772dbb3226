/*
 * The batch simulators (the sampled loop, ftk_simulate_batch, and the sensor
 * loop, ftk_simulate_sensing_batch): many robots tracking one reference, split
 * over POSIX threads. Kept out of the core library so that the core uses no threads;
 * compiled with -DFTK_NO_THREADS every block runs on the calling thread.
 */
#if !defined(FTK_NO_THREADS) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 200809L
#endif

#include "ftk_robot.h"
#include "ftk_sensing.h"

#ifndef FTK_NO_THREADS
#include <pthread.h>
#endif

/*
 * Robots of a batch are simulated in lockstep groups: they share each sample's
 * reference, and the independent robots give the processor work to overlap
 * (one robot alone is a chain of dependent operations). Each robot's
 * arithmetic is exactly that of run() in ftk_sim.c.
 */
#define FTK_GROUP 4

static void run_group(const ftk_trajectory *traj, const ftk_sim_settings *sim, size_t n, ftk_robot *robots,
                      int count)
{
    const ftk_real dt = FTK_R(1.0) / sim->rate_hz;
    const ftk_real h = dt / (ftk_real)sim->substeps;
    ftk_reference_plan plan;
    ftk_real ref[6];
    size_t k;
    int j, active = count;
    ftk_sim_plan_reference(&plan, traj);
    for (k = 0; k <= n && active > 0; ++k) {
        const ftk_real t = (ftk_real)k * dt;
        const ftk_status status = plan_eval(&plan, t, ref);
        if (status != FTK_OK) {
            for (j = 0; j < count; ++j) {
                if (robots[j].status == FTK_OK) {
                    robots[j].status = status;
                }
            }
            return;
        }
        active = 0;
        for (j = 0; j < count; ++j) {
            if (robots[j].status == FTK_OK) {
                robot_sample(&robots[j], t, ref, h, sim->substeps, k == n, NULL);
                active += robots[j].status == FTK_OK;
            }
        }
    }
}

typedef struct ftk_batch_job {
    const ftk_trajectory *traj;
    const ftk_sim_settings *sim;
    size_t n_intervals;
    size_t begin;
    size_t end;
    const ftk_config *configs;
    const ftk_initial *initials;
    ftk_run_summary *summaries;
} ftk_batch_job;

static void run_block(const ftk_batch_job *job)
{
    ftk_robot robots[FTK_GROUP];
    size_t members[FTK_GROUP];
    size_t i = job->begin;
    int j, count;
    while (i < job->end) {
        /* gather up to FTK_GROUP valid robots; invalid ones are answered at once */
        count = 0;
        while (i < job->end && count < FTK_GROUP) {
            ftk_run_summary *out = &job->summaries[i];
            ftk_status status = ftk_config_check(&job->configs[i]);
            if (status == FTK_OK) {
                status = ftk_sim_check_initial(&job->initials[i]);
            }
            if (status == FTK_OK) {
                robot_init(&robots[count], &job->configs[i], &job->initials[i]);
                members[count++] = i;
            } else {
                ftk_sim_zero_initial(&out->final);
                out->max_error = 0;
                out->final_error = 0;
                out->status = status;
            }
            ++i;
        }
        run_group(job->traj, job->sim, job->n_intervals, robots, count);
        for (j = 0; j < count; ++j) {
            ftk_run_summary *out = &job->summaries[members[j]];
            robot_result(&robots[j], &out->final, &out->max_error, &out->final_error);
            out->status = robots[j].status;
        }
    }
}

#ifndef FTK_NO_THREADS
static void *run_block_thread(void *arg)
{
    run_block((const ftk_batch_job *)arg);
    return NULL;
}
#endif

ftk_status ftk_simulate_batch(const ftk_trajectory *traj, const ftk_sim_settings *sim, size_t n,
                              const ftk_config *configs, const ftk_initial *initials,
                              ftk_run_summary *summaries, int n_threads)
{
    ftk_batch_job jobs[FTK_MAX_THREADS];
    size_t n_intervals = 0, i, chunk;
    int j, workers, started = 0;
    ftk_status status;

    if (traj == NULL || sim == NULL || ((configs == NULL || initials == NULL || summaries == NULL) && n > 0)) {
        return FTK_ERR_NULL;
    }
    if (n_threads < 1 || n_threads > FTK_MAX_THREADS) {
        return FTK_ERR_RANGE;
    }
    status = ftk_trajectory_check(traj);
    if (status == FTK_OK) {
        status = ftk_sim_check_settings(sim, &n_intervals);
    }
    if (status != FTK_OK) {
        return status;
    }
    if (n == 0) {
        return FTK_OK;
    }
    workers = (size_t)n_threads < n ? n_threads : (int)n;
#ifdef FTK_NO_THREADS
    workers = 1;
#endif
    chunk = (n + (size_t)workers - 1) / (size_t)workers;
    for (j = 0; j < workers; ++j) {
        jobs[j].traj = traj;
        jobs[j].sim = sim;
        jobs[j].n_intervals = n_intervals;
        jobs[j].begin = (size_t)j * chunk < n ? (size_t)j * chunk : n;
        jobs[j].end = jobs[j].begin + chunk < n ? jobs[j].begin + chunk : n;
        jobs[j].configs = configs;
        jobs[j].initials = initials;
        jobs[j].summaries = summaries;
    }
#ifndef FTK_NO_THREADS
    {
        pthread_t threads[FTK_MAX_THREADS];
        int thread_failed = 0;
        /* Block 0 runs on the calling thread; the others on their own threads. */
        for (j = 1; j < workers; ++j) {
            if (pthread_create(&threads[j], NULL, run_block_thread, &jobs[j]) != 0) {
                thread_failed = 1;
                break;
            }
            started = j;
        }
        run_block(&jobs[0]);
        for (j = 1; j <= started; ++j) {
            pthread_join(threads[j], NULL);
        }
        if (thread_failed) {
            /* Mark the robots whose block never ran. */
            for (j = started + 1; j < workers; ++j) {
                for (i = jobs[j].begin; i < jobs[j].end; ++i) {
                    ftk_sim_zero_initial(&summaries[i].final);
                    summaries[i].max_error = 0;
                    summaries[i].final_error = 0;
                    summaries[i].status = FTK_ERR_THREAD;
                }
            }
            return FTK_ERR_THREAD;
        }
    }
#else
    (void)started;
    run_block(&jobs[0]);
    for (j = 1; j < workers; ++j) {
        run_block(&jobs[j]);
    }
#endif
    for (i = 0; i < n; ++i) {
        if (summaries[i].status != FTK_OK) {
            return summaries[i].status;
        }
    }
    return FTK_OK;
}

/* ------------------------------------------------------------------ the sensor loop */

/* Robots of a sensing batch stepped together: they share each step's schedule and reference. */
#define FTK_SENSING_GROUP 8

typedef struct ftk_sensing_job {
    const ftk_sensing_plan *plan;
    size_t begin, end;
    const ftk_plant_params *plants;
    const ftk_sensing_draws *draws;
    const ftk_sensing_record *record;
    ftk_real *workspace;
    size_t per_robot;
    ftk_sensing_summary *summaries;
} ftk_sensing_job;

static void sensing_group(const ftk_sensing_plan *plan, ftk_sensing_robot *robots, int count)
{
    ftk_sensing_clock clk;
    ftk_real ref[6];
    size_t k;
    int j, active = count;
    for (k = 0; k <= plan->n && active > 0; ++k) {
        ftk_status status;
        ftk_sensing_tick(plan, &clk, k);
        status = plan_eval(&plan->reference, clk.t, ref);
        active = 0;
        for (j = 0; j < count; ++j) {
            if (robots[j].status == FTK_OK) {
                if (status != FTK_OK) {
                    robots[j].status = status;
                    continue;
                }
                ftk_sensing_robot_step(&robots[j], &clk, ref);
                active += robots[j].status == FTK_OK;
            }
        }
    }
}

static void sensing_block(const ftk_sensing_job *job)
{
    ftk_sensing_robot robots[FTK_SENSING_GROUP];
    size_t members[FTK_SENSING_GROUP];
    size_t i = job->begin;
    int j, count;
    while (i < job->end) {
        count = 0;
        while (i < job->end && count < FTK_SENSING_GROUP) {
            const ftk_status status = ftk_sensing_check_robot(job->plan, &job->plants[i], job->draws);
            if (status == FTK_OK) {
                ftk_sensing_robot_init(&robots[count], job->plan, &job->plants[i], job->draws, job->record, i,
                                       job->workspace + i * job->per_robot);
                members[count++] = i;
            } else {
                memset(&job->summaries[i], 0, sizeof job->summaries[i]);
                job->summaries[i].status = status;
            }
            ++i;
        }
        sensing_group(job->plan, robots, count);
        for (j = 0; j < count; ++j) {
            job->summaries[members[j]].fixes_rejected = robots[j].rejected;
            job->summaries[members[j]].status = robots[j].status;
            ftk_sensing_robot_metrics(&robots[j], &job->summaries[members[j]].metrics);
        }
    }
}

#ifndef FTK_NO_THREADS
static void *sensing_block_thread(void *arg)
{
    sensing_block((const ftk_sensing_job *)arg);
    return NULL;
}
#endif

/* Run the blocks: block 0 on the calling thread, the others on their own threads. */
static ftk_status run_sensing_jobs(ftk_sensing_job *jobs, int workers)
{
    int j;
#ifndef FTK_NO_THREADS
    pthread_t threads[FTK_MAX_THREADS];
    int started = 0, failed = 0;
    size_t i;
    for (j = 1; j < workers; ++j) {
        if (pthread_create(&threads[j], NULL, sensing_block_thread, &jobs[j]) != 0) {
            failed = 1;
            break;
        }
        started = j;
    }
    sensing_block(&jobs[0]);
    for (j = 1; j <= started; ++j) {
        pthread_join(threads[j], NULL);
    }
    if (failed) {
        for (j = started + 1; j < workers; ++j) {
            for (i = jobs[j].begin; i < jobs[j].end; ++i) {
                memset(&jobs[j].summaries[i], 0, sizeof jobs[j].summaries[i]);
                jobs[j].summaries[i].status = FTK_ERR_THREAD;
            }
        }
        return FTK_ERR_THREAD;
    }
#else
    for (j = 0; j < workers; ++j) {
        sensing_block(&jobs[j]);
    }
#endif
    return FTK_OK;
}

ftk_status ftk_simulate_sensing_batch(const ftk_config *cfg, const ftk_trajectory *traj,
                                      const ftk_sensing_config *scfg, const ftk_initial *initial, size_t n,
                                      const ftk_plant_params *plants, const ftk_sensing_draws *draws,
                                      const ftk_sensing_record *record, ftk_real *workspace, size_t workspace_size,
                                      ftk_sensing_summary *summaries, int n_threads)
{
    ftk_sensing_job jobs[FTK_MAX_THREADS];
    ftk_sensing_plan plan;
    size_t i, chunk, per_robot;
    int j, workers;
    ftk_status status;
    if (n > 0 && (plants == NULL || draws == NULL || summaries == NULL || workspace == NULL)) {
        return FTK_ERR_NULL;
    }
    if (n_threads < 1 || n_threads > FTK_MAX_THREADS) {
        return FTK_ERR_RANGE;
    }
    status = ftk_sensing_prepare(&plan, cfg, traj, scfg, initial);
    if (status != FTK_OK || n == 0) {
        return status;
    }
    per_robot = ftk_sensing_workspace(&plan);
    if (per_robot > 0 && workspace_size / per_robot < n) {
        return FTK_ERR_CAPACITY;
    }
    workers = (size_t)n_threads < n ? n_threads : (int)n;
#ifdef FTK_NO_THREADS
    workers = 1;
#endif
    chunk = (n + (size_t)workers - 1) / (size_t)workers;
    for (j = 0; j < workers; ++j) {
        jobs[j].plan = &plan;
        jobs[j].begin = (size_t)j * chunk < n ? (size_t)j * chunk : n;
        jobs[j].end = jobs[j].begin + chunk < n ? jobs[j].begin + chunk : n;
        jobs[j].plants = plants;
        jobs[j].draws = draws;
        jobs[j].record = record;
        jobs[j].workspace = workspace;
        jobs[j].per_robot = per_robot;
        jobs[j].summaries = summaries;
    }
    status = run_sensing_jobs(jobs, workers);
    if (status != FTK_OK) {
        return status;
    }
    for (i = 0; i < n; ++i) {
        if (summaries[i].status != FTK_OK) {
            return summaries[i].status;
        }
    }
    return FTK_OK;
}
